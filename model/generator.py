"""The whole generator: text -> length -> codes -> decode with phase -> normalised joints.

Normalisation statistics (per-coordinate mean/std of canonical joints), the data set's mean
speed v_bar and the angle limits live in buffers, so they travel with the weights.
"""
from __future__ import annotations

import dataclasses

import torch
from torch import nn

from ..core.kinematics import NUM_ANGLES
from ..core.skeleton import NECK
from . import representation as rep
from .config import ModelConfig
from .hlc import HLC, BranchOutput
from .layers import upsample_time
from .predictor import CodePredictor, LengthPredictor, head_names
from .rtp import RTP, PhaseOutput
from .text_encoder import build_text_encoder


@dataclasses.dataclass
class Reconstruction:
    features: torch.Tensor          # (B, T, 150) normalised
    shape: BranchOutput
    motion: BranchOutput
    phase: PhaseOutput | None


class SignGenerator(nn.Module):
    def __init__(self, cfg: ModelConfig, vocab_size: int) -> None:
        super().__init__()
        self.cfg = cfg
        feat = cfg.num_joints * 3
        self.text_encoder = build_text_encoder(cfg, vocab_size)
        self.hlc = HLC(cfg)
        self.rtp = RTP(cfg) if cfg.use_rtp else None
        self.length = LengthPredictor(cfg)
        self.codes = CodePredictor(cfg)
        self.register_buffer("feat_mean", torch.zeros(feat))
        self.register_buffer("feat_std", torch.ones(feat))
        self.register_buffer("v_bar", torch.ones(()))
        self.register_buffer("angle_limits", torch.zeros(NUM_ANGLES, 2))
        # fixed structure, not weights: rebuilt from the skeleton, never saved
        self.register_buffer("ancestors", torch.from_numpy(rep.ANCESTORS), persistent=False)
        self.register_buffer("parent_index", torch.from_numpy(rep.PARENT_INDEX),
                             persistent=False)
        self.register_buffer("is_neck", torch.arange(cfg.num_joints) == NECK, persistent=False)

    # --- normalisation -------------------------------------------------------------------
    def normalise(self, joints: torch.Tensor) -> torch.Tensor:
        """(B, T, 50, 3) canonical -> (B, T, 150) normalised features (parent-relative
        offsets with cfg.parent_relative, model.representation)."""
        if self.cfg.parent_relative:
            offsets = joints - joints[..., self.parent_index, :]
            joints = torch.where(self.is_neck[:, None], joints, offsets)
        return (joints.flatten(-2) - self.feat_mean) / self.feat_std

    def denormalise(self, features: torch.Tensor) -> torch.Tensor:
        out = (features * self.feat_std + self.feat_mean).unflatten(-1, (self.cfg.num_joints, 3))
        if self.cfg.parent_relative:  # joints = sum of the offsets along the chain
            out = torch.matmul(self.ancestors, out)
        return out

    # --- pieces --------------------------------------------------------------------------
    def encode_text(self, tokens: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        return self.text_encoder(tokens, mask)

    def phase(self, z_m: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor | None,
              mask: torch.Tensor | None = None, speed: torch.Tensor | float = 1.0
              ) -> PhaseOutput | None:
        if self.rtp is None:
            return None
        return self.rtp(upsample_time(z_m, self.cfg.down), text, text_mask, mask, speed)

    def reconstruct(self, features: torch.Tensor, mask: torch.Tensor | None,
                    text: torch.Tensor | None = None, text_mask: torch.Tensor | None = None,
                    use_phase: bool = True) -> Reconstruction:
        """Auto-encode ground-truth features through the codebooks (HLC training path)."""
        shape, motion = self.hlc.encode(features, mask)
        phase = None
        if use_phase and text is not None:
            phase = self.phase(motion.latent, text, text_mask, mask)
        out = self.hlc.decode(shape.latent, motion.latent,
                              None if phase is None else phase.embedding, mask)
        return Reconstruction(out, shape, motion, phase)

    def code_targets(self, shape: BranchOutput, motion: BranchOutput) -> dict[str, torch.Tensor]:
        out = {"shape_btm": shape.btm.indices, "motion_btm": motion.btm.indices}
        if self.cfg.use_hierarchy:
            out["shape_top"] = shape.top.indices
            out["motion_top"] = motion.top.indices
        return out

    def select_codes(self, logits: dict[str, torch.Tensor], noise: torch.Tensor | None,
                     temperature: torch.Tensor | float) -> dict[str, torch.Tensor]:
        """argmax(logits + temperature * Gumbel(noise)); noise (B, S, 4, Kmax) uniform(0,1)."""
        picked = {}
        for h, name in enumerate(head_names(self.cfg)):
            lg = logits[name]
            if noise is not None:
                u = noise[:, : lg.shape[1], h, : lg.shape[2]].clamp(1e-6, 1.0 - 1e-6)
                lg = lg + temperature * (-torch.log(-torch.log(u)))
            picked[name] = lg.argmax(-1)
        return picked

    def decode_codes(self, codes: dict[str, torch.Tensor], text: torch.Tensor,
                     text_mask: torch.Tensor | None, speed: torch.Tensor | float = 1.0
                     ) -> tuple[torch.Tensor, PhaseOutput | None]:
        hl = self.hlc
        s_btm = hl.shape.vq_btm.lookup(codes["shape_btm"])
        m_btm = hl.motion.vq_btm.lookup(codes["motion_btm"])
        s_top = hl.shape.vq_top.lookup(codes["shape_top"]) if self.cfg.use_hierarchy else None
        m_top = hl.motion.vq_top.lookup(codes["motion_top"]) if self.cfg.use_hierarchy else None
        z_s = hl.shape.latent_from_codes(s_btm, s_top)
        z_m = hl.motion.latent_from_codes(m_btm, m_top)
        phase = self.phase(z_m, text, text_mask, None, speed)
        out = hl.decode(z_s, z_m, None if phase is None else phase.embedding)
        return out, phase

    # --- inference -----------------------------------------------------------------------
    def generate(self, tokens: torch.Tensor, noise: torch.Tensor,
                 temperature: torch.Tensor | float = 0.0, speed: torch.Tensor | float = 1.0
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One text (1, N) -> (features (1, S*down, 150), log_length (1,), dphi (1, S*down)).

        The number of code steps S is the size of axis 1 of `noise` (1, S, 4, Kmax); the caller
        runs once with a small S to read the predicted length, then with the real S.
        """
        text = self.encode_text(tokens, None)
        log_len = self.length(text, None)
        logits = self.codes(text, None, noise)
        codes = self.select_codes(logits, noise, temperature)
        out, phase = self.decode_codes(codes, text, None, speed)
        dphi = phase.dphi if phase is not None else torch.zeros_like(out[..., 0])
        return out, log_len, dphi

    @property
    def k_max(self) -> int:
        return max(self.cfg.k_btm, self.cfg.k_top if self.cfg.use_hierarchy else 0)


class ExportWrapper(nn.Module):
    """The graph exported to ONNX: inputs tokens, noise, temperature, speed."""

    def __init__(self, model: SignGenerator) -> None:
        super().__init__()
        self.model = model

    def forward(self, tokens: torch.Tensor, noise: torch.Tensor, temperature: torch.Tensor,
                speed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.model.generate(tokens, noise, temperature, speed)


