"""RTP: rhythm-tempered phase.

dphi_t = sigmoid(MLP(Attn(Z_m, H_text))) * alpha_max   (monotone phase by construction)
phi_t  = sum_{tau <= t} dphi_tau
p_t    = Predictor(sinusoid(phi_t)) in R^16  -> AdaIN in every decoder layer (hlc.FusionDecoder)
L_RTP  = mean_t (dphi_t - ||x_{t+1} - x_t|| / v_bar)^2
"""
from __future__ import annotations

import dataclasses

import torch
from torch import nn

from .config import ModelConfig
from .layers import Attention, Block, positions_like, sinusoidal


@dataclasses.dataclass
class PhaseOutput:
    dphi: torch.Tensor   # (B, T) increments in (0, alpha_max * speed)
    phi: torch.Tensor    # (B, T) cumulative phase, non-decreasing
    embedding: torch.Tensor  # (B, T, phase_dim)


class RTP(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.query = nn.Linear(d, d)
        self.attn = Attention(d, cfg.heads, cfg.dropout, d_kv=cfg.text_d_model)
        self.mlp = nn.Sequential(nn.Linear(2 * d, d), nn.GELU(), nn.Linear(d, 1))
        self.embed_in = nn.Linear(2 * cfg.phase_freqs, d)
        self.layers = nn.ModuleList(Block(d, cfg.heads, cfg.ffn, cfg.dropout, gated=True)
                                    for _ in range(cfg.rtp_layers))
        self.embed_out = nn.Linear(d, cfg.phase_dim)

    def phase_features(self, phi: torch.Tensor) -> torch.Tensor:
        """Sinusoidal embedding of the (unbounded) phase, frequencies 2^-k."""
        freqs = torch.pow(2.0, -torch.arange(self.cfg.phase_freqs, dtype=torch.float32,
                                             device=phi.device))
        ang = phi.unsqueeze(-1) * freqs
        return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)

    def forward(self, z_m_frames: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor | None,
                mask: torch.Tensor | None = None, speed: torch.Tensor | float = 1.0) -> PhaseOutput:
        """z_m_frames (B, T, D): the motion latent at frame rate; text (B, N, Dt)."""
        q = self.query(z_m_frames) + sinusoidal(positions_like(z_m_frames),
                                                   self.cfg.d_model)
        ctx = self.attn(q, text, key_mask=text_mask)
        dphi = torch.sigmoid(self.mlp(torch.cat([q, ctx], dim=-1))).squeeze(-1)
        dphi = dphi * self.cfg.alpha_max * speed
        if mask is not None:
            dphi = dphi * mask.to(dphi.dtype)
        phi = torch.cumsum(dphi, dim=1)
        h = self.embed_in(self.phase_features(phi))
        for layer in self.layers:
            h = layer(h, mask)
        return PhaseOutput(dphi, phi, self.embed_out(h))


def rhythm_target(x: torch.Tensor, v_bar: float, joint_mask: torch.Tensor | None = None
                  ) -> torch.Tensor:
    """(B, T-1) normalised speed ||x_{t+1} - x_t|| / v_bar (mean over joints, as
    core.kinematics.speed; only joints seen in both frames), from canonical joints (B, T, J, 3)."""
    v = torch.linalg.norm(x[:, 1:] - x[:, :-1], dim=-1)
    if joint_mask is None:
        v = v.mean(-1)
    else:
        both = (joint_mask[:, 1:] & joint_mask[:, :-1]).to(v.dtype)
        v = (v * both).sum(-1) / both.sum(-1).clamp_min(1.0)
    return v / max(float(v_bar), 1e-8)


def rhythm_loss(dphi: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None
                ) -> torch.Tensor:
    """mean over valid steps of (dphi_t - v_t / v_bar)^2; dphi (B, T), target (B, T-1)."""
    err = (dphi[:, :-1] - target) ** 2
    if mask is None:
        return err.mean()
    valid = (mask[:, 1:] & mask[:, :-1]).to(err.dtype)
    return (err * valid).sum() / valid.sum().clamp_min(1.0)


def rhythm_alignment_score(dphi: torch.Tensor, target: torch.Tensor) -> float:
    """RAS: Pearson correlation of predicted phase speed and true motion speed (1-D)."""
    a = dphi[: target.shape[0]].double().flatten()
    b = target.double().flatten()
    a, b = a - a.mean(), b - b.mean()
    den = torch.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else 0.0
