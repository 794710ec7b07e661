"""HLC: hierarchical latent codebooks with decoupled shape and motion branches.

Shape encoder E_s reads coordinates X; motion encoder E_m reads temporal differences dX
(it cannot see absolute position). Each branch downsamples time by `down` (strided convs),
runs Transformer layers (Conv1D before each FFN) and quantises a bottom level (K_btm, one code
per `down` frames, hand detail); with `use_hierarchy` a top level (K_top, one code per
2*down frames, an extra strided conv and layer for a larger receptive field) quantises the
slow part first and the bottom level quantises what the top level left (residual).
The fusion decoder runs over [z_s ; z_m] with AdaIN phase injection in every layer.
"""
from __future__ import annotations

import dataclasses

import torch
from torch import nn

from .config import ModelConfig
from .layers import Block, downsample_mask, positions_like, sinusoidal, upsample_time
from .vq import VectorQuantizer, VQOutput


@dataclasses.dataclass
class BranchOutput:
    latent: torch.Tensor            # (B, T/down, D) decoder-side latent of this branch
    pre_quant: torch.Tensor         # (B, T/down, C) encoder output before bottom VQ (for HSIC)
    btm: VQOutput
    top: VQOutput | None


class Branch(nn.Module):
    """One encoder (shape or motion) with its codebooks."""

    def __init__(self, cfg: ModelConfig, in_dim: int) -> None:
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.inp = nn.Linear(in_dim, d)
        steps = []
        for _ in range({2: 1, 4: 2, 8: 3}[cfg.down]):
            steps += [nn.Conv1d(d, d, kernel_size=4, stride=2, padding=1), nn.GELU()]
        self.down = nn.Sequential(*steps)
        self.layers = nn.ModuleList(Block(d, cfg.heads, cfg.ffn, cfg.dropout)
                                    for _ in range(cfg.enc_layers))
        self.to_btm = nn.Linear(d, cfg.code_dim)
        self.vq_btm = VectorQuantizer(cfg.k_btm, cfg.code_dim, cfg.vq_decay, cfg.vq_beta,
                                      cfg.revive_every)
        self.from_btm = nn.Linear(cfg.code_dim, d)
        if cfg.use_hierarchy:
            self.top_down = nn.Conv1d(d, d, kernel_size=4, stride=2, padding=1)
            self.top_layer = Block(d, cfg.heads, cfg.ffn, cfg.dropout)
            self.to_top = nn.Linear(d, cfg.code_dim)
            self.vq_top = VectorQuantizer(cfg.k_top, cfg.code_dim, cfg.vq_decay, cfg.vq_beta,
                                          cfg.revive_every)
            self.from_top = nn.Linear(cfg.code_dim, d)
            self.top_to_btm = nn.Linear(cfg.code_dim, cfg.code_dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None) -> BranchOutput:
        h = self.down(self.inp(x).transpose(1, 2)).transpose(1, 2)
        m = downsample_mask(mask, self.cfg.down)
        h = h + sinusoidal(positions_like(h), self.cfg.d_model)
        for layer in self.layers:
            h = layer(h, m)
        z_btm = self.to_btm(h)
        top_out = None
        latent_top = 0.0
        if self.cfg.use_hierarchy:
            t = self.top_down(h.transpose(1, 2)).transpose(1, 2)
            mt = downsample_mask(m, 2)
            t = self.top_layer(t, mt)
            top_out = self.vq_top(self.to_top(t), mt)
            up = upsample_time(top_out.quantized, 2)
            z_btm = z_btm - self.top_to_btm(up)          # bottom codes the residual detail
            latent_top = self.from_top(up) + 0.0
        btm_out = self.vq_btm(z_btm, m)
        latent = self.from_btm(btm_out.quantized) + latent_top
        return BranchOutput(latent, z_btm, btm_out, top_out)

    def latent_from_codes(self, btm: torch.Tensor, top: torch.Tensor | None) -> torch.Tensor:
        """Decoder-side latent from code vectors: btm (B, S, C), top (B, S/2, C) or None."""
        latent = self.from_btm(btm)
        if self.cfg.use_hierarchy and top is not None:
            latent = latent + self.from_top(upsample_time(top, 2))
        return latent


class FusionDecoder(nn.Module):
    """[z_s ; z_m] -> frames, with the phase embedding injected by AdaIN in every layer."""

    def __init__(self, cfg: ModelConfig, out_dim: int) -> None:
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.fuse = nn.Linear(2 * d, d)
        self.smooth = nn.Conv1d(d, d, kernel_size=2 * cfg.down - 1, padding=cfg.down - 1)
        self.layers = nn.ModuleList(Block(d, cfg.heads, cfg.ffn, cfg.dropout,
                                          phase_dim=cfg.phase_dim)
                                    for _ in range(cfg.dec_layers))
        self.out = nn.Linear(d, out_dim)

    def forward(self, z_s: torch.Tensor, z_m: torch.Tensor, phase: torch.Tensor | None,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        z = self.fuse(torch.cat([z_s, z_m], dim=-1))
        h = upsample_time(z, self.cfg.down)
        h = self.smooth(h.transpose(1, 2)).transpose(1, 2)
        h = h + sinusoidal(positions_like(h), self.cfg.d_model)
        for layer in self.layers:
            h = layer(h, mask, phase=phase)
        return self.out(h)


class HLC(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        feat = cfg.num_joints * 3
        self.cfg = cfg
        self.shape = Branch(cfg, feat)
        self.motion = Branch(cfg, feat)
        self.decoder = FusionDecoder(cfg, feat)

    @staticmethod
    def motion_input(x: torch.Tensor) -> torch.Tensor:
        """dX_t = x_t - x_{t-1}, zero at t = 0."""
        return torch.cat([torch.zeros_like(x[:, :1]), x[:, 1:] - x[:, :-1]], dim=1)

    def encode(self, x: torch.Tensor, mask: torch.Tensor | None = None
               ) -> tuple[BranchOutput, BranchOutput]:
        """x (B, T, 150) normalised features, T a multiple of cfg.frame_multiple."""
        return self.shape(x, mask), self.motion(self.motion_input(x), mask)

    def decode(self, z_s: torch.Tensor, z_m: torch.Tensor, phase: torch.Tensor | None = None,
               mask: torch.Tensor | None = None) -> torch.Tensor:
        return self.decoder(z_s, z_m, phase, mask)

    def codebooks(self) -> list[VectorQuantizer]:
        out = [self.shape.vq_btm, self.motion.vq_btm]
        if self.cfg.use_hierarchy:
            out += [self.shape.vq_top, self.motion.vq_top]
        return out
