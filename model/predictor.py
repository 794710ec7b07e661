"""Text -> length and text -> codes (non-autoregressive).

The thesis does not say how T is chosen or how codes align in time (method.md, Decision):
the length predictor regresses log(frames) from the pooled text; the code predictor runs
T/down learned time queries (sinusoids of the absolute step and of the relative position
step/steps, so any length works) through Transformer layers that cross-attend to the text
and predicts every code index of both branches and both levels in one shot. It is trained
with cross-entropy against the codes the (frozen) HLC encoder assigns to the ground truth.
"""
from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

from .config import ModelConfig
from .layers import Block, positions_like, sinusoidal

HEADS = ("shape_btm", "motion_btm", "shape_top", "motion_top")


def head_names(cfg: ModelConfig) -> tuple[str, ...]:
    return HEADS if cfg.use_hierarchy else HEADS[:2]


class LengthPredictor(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.text_d_model
        self.mlp = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, 1))
        nn.init.constant_(self.mlp[-1].bias, 4.5)  # ~90 frames, a typical phrase

    def forward(self, text: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """(B,) predicted log(number of frames)."""
        if mask is None:
            pooled = text.mean(1)
        else:
            m = mask.to(text.dtype).unsqueeze(-1)
            pooled = (text * m).sum(1) / m.sum(1).clamp_min(1.0)
        return self.mlp(pooled).squeeze(-1)


class CodePredictor(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.query = nn.Linear(2 * d, d)
        self.layers = nn.ModuleList(Block(d, cfg.heads, cfg.ffn, cfg.dropout,
                                          cross_dim=cfg.text_d_model)
                                    for _ in range(cfg.pred_layers))
        self.norm = nn.LayerNorm(d)
        # two projections of the shared state select codes in the shape and motion branches
        self.proj_shape = nn.Linear(d, d)
        self.proj_motion = nn.Linear(d, d)
        self.heads = nn.ModuleDict()
        for name in head_names(cfg):
            k = cfg.k_btm if name.endswith("btm") else cfg.k_top
            self.heads[name] = nn.Linear(d, k)

    def queries(self, like: torch.Tensor, steps: torch.Tensor | None = None) -> torch.Tensor:
        """(B, S, D) time queries, S = like.shape[1]; `steps` (B,) the true number of steps
        of each sample (padding excluded), default S."""
        pos = positions_like(like)                      # (S,)
        total = pos[-1:] + 1.0 if steps is None else steps.float().unsqueeze(-1)  # (1|B, 1)
        rel = pos.unsqueeze(0) / total                  # (1|B, S)
        d = self.cfg.d_model
        q = torch.cat([sinusoidal(pos, d).unsqueeze(0).expand(rel.shape[0], -1, -1),
                       sinusoidal(rel * 1000.0, d)], dim=-1)
        return self.query(q)

    def forward(self, text: torch.Tensor, text_mask: torch.Tensor | None, steps_like: torch.Tensor,
                step_mask: torch.Tensor | None = None, steps: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """Logits per head: *_btm (B, S, K_btm), *_top (B, S/2, K_top); steps_like (B, S, ...)."""
        h = self.queries(steps_like, steps).expand(text.shape[0], -1, -1)
        for layer in self.layers:
            h = layer(h, step_mask, memory=text, memory_mask=text_mask)
        h = self.norm(h)
        hs, hm = self.proj_shape(h), self.proj_motion(h)
        out = {"shape_btm": self.heads["shape_btm"](hs),
               "motion_btm": self.heads["motion_btm"](hm)}
        if self.cfg.use_hierarchy:
            b, s, d = hs.shape
            pool = lambda x: x.reshape(b, s // 2, 2, d).mean(2)  # noqa: E731
            out["shape_top"] = self.heads["shape_top"](pool(hs))
            out["motion_top"] = self.heads["motion_top"](pool(hm))
        return out


def code_loss(logits: dict[str, torch.Tensor], targets: dict[str, torch.Tensor],
              step_mask: torch.Tensor | None) -> tuple[torch.Tensor, dict[str, float]]:
    """Mean cross-entropy over heads and valid steps; also per-head accuracy."""
    total = 0.0
    acc: dict[str, float] = {}
    for name, lg in logits.items():
        tgt = targets[name]
        m = step_mask
        if m is not None and m.shape[1] != tgt.shape[1]:
            m = m.reshape(m.shape[0], tgt.shape[1], -1).any(-1)
        ce = F.cross_entropy(lg.transpose(1, 2), tgt, reduction="none")
        mf = torch.ones_like(ce) if m is None else m.to(ce.dtype)
        total = total + (ce * mf).sum() / mf.sum().clamp_min(1.0)
        with torch.no_grad():
            acc[name] = float(((lg.argmax(-1) == tgt).to(ce.dtype) * mf).sum()
                              / mf.sum().clamp_min(1.0))
    return total / max(len(logits), 1), acc
