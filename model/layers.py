"""Transformer building blocks shared by the encoders, decoder, predictor and RTP.

Attention is written out with matmul/softmax (not nn.MultiheadAttention) so the same code
exports to ONNX with a dynamic time axis and runs identically in onnxruntime.
"""
from __future__ import annotations

import math

import torch
from torch import nn
import torch.nn.functional as F


def sinusoidal(positions: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(..., dim) sin/cos embedding of float positions (...,)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32,
                                                           device=positions.device) / half)
    angles = positions.float().unsqueeze(-1) * freqs
    emb = torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)
    if dim % 2:
        emb = F.pad(emb, (0, 1))
    return emb


def positions_like(x: torch.Tensor) -> torch.Tensor:
    """(T,) float frame indices for a (B, T, ...) tensor, traced with a dynamic T."""
    y = x[0]
    while y.dim() > 1:
        y = y[..., 0]
    ones = torch.ones_like(y, dtype=torch.float32)
    return torch.cumsum(ones, dim=0) - 1.0


class Attention(nn.Module):
    def __init__(self, d_model: int, heads: int, dropout: float, d_kv: int | None = None) -> None:
        super().__init__()
        if d_model % heads:
            raise ValueError(f"d_model {d_model} is not divisible by heads {heads}")
        self.heads = heads
        self.d_head = d_model // heads
        self.scale = 1.0 / math.sqrt(self.d_head)
        self.q = nn.Linear(d_model, d_model)
        self.kv = nn.Linear(d_kv or d_model, 2 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None,
                key_mask: torch.Tensor | None = None) -> torch.Tensor:
        """x (B,T,D) attends to memory (B,S,Dkv) (itself when None); key_mask (B,S) True=valid."""
        memory = x if memory is None else memory
        b = x.shape[0]
        q = self.q(x).reshape(b, -1, self.heads, self.d_head).transpose(1, 2)
        k, v = self.kv(memory).chunk(2, dim=-1)
        k = k.reshape(b, -1, self.heads, self.d_head).transpose(1, 2)
        v = v.reshape(b, -1, self.heads, self.d_head).transpose(1, 2)
        scores = (q @ k.transpose(-1, -2)) * self.scale
        if key_mask is not None:
            scores = scores.masked_fill(~key_mask[:, None, None, :], -1e9)
        weights = self.drop(torch.softmax(scores, dim=-1))
        y = (weights @ v).transpose(1, 2).reshape(b, -1, self.heads * self.d_head)
        return self.out(y)


class AdaIN(nn.Module):
    """h~ = a_t * Norm(h_t) + b_t with (a_t, b_t) = W_p p_t + c_p (identity when p is None).

    W_p starts at zero and a is parameterised as 1 + a', so a decoder trained without phase
    (stage 1, or the w/o-RTP ablation) is unchanged until RTP learns something.
    """

    def __init__(self, d_model: int, phase_dim: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(d_model)
        self.adain = nn.Linear(phase_dim, 2 * d_model) if phase_dim else None
        if self.adain is not None:
            nn.init.zeros_(self.adain.weight)
            nn.init.zeros_(self.adain.bias)

    def forward(self, h: torch.Tensor, phase: torch.Tensor | None = None) -> torch.Tensor:
        h = self.norm(h)
        if phase is None or self.adain is None:
            return h
        a, b = self.adain(phase).chunk(2, dim=-1)
        return (1.0 + a) * h + b


class ConvFFN(nn.Module):
    """Temporal Conv1D (kernel 3) then the position-wise FFN, as the thesis' encoder layer."""

    def __init__(self, d_model: int, ffn: int, dropout: float, gated: bool = False) -> None:
        super().__init__()
        self.conv = nn.Conv1d(d_model, d_model, kernel_size=3, padding=1)
        self.gated = gated
        self.fc1 = nn.Linear(d_model, ffn * (2 if gated else 1))
        self.fc2 = nn.Linear(ffn, d_model)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        if mask is not None:  # padded frames must not leak through the convolution
            x = x * mask.unsqueeze(-1).to(x.dtype)
        x = self.conv(x.transpose(1, 2)).transpose(1, 2)
        if self.gated:
            a, g = self.fc1(x).chunk(2, dim=-1)
            h = a * torch.sigmoid(g)
        else:
            h = F.gelu(self.fc1(x))
        return self.fc2(self.drop(h))


class Block(nn.Module):
    """Pre-norm layer: self-attention, optional cross-attention, Conv1D + FFN.

    With phase_dim > 0 every norm is an AdaIN fed by the phase embedding (decoder layers).
    """

    def __init__(self, d_model: int, heads: int, ffn: int, dropout: float, *,
                 cross_dim: int | None = None, phase_dim: int = 0, gated: bool = False) -> None:
        super().__init__()
        self.norm1 = AdaIN(d_model, phase_dim)
        self.attn = Attention(d_model, heads, dropout)
        self.cross = Attention(d_model, heads, dropout, d_kv=cross_dim) if cross_dim else None
        self.norm_c = AdaIN(d_model, phase_dim) if cross_dim else None
        self.norm2 = AdaIN(d_model, phase_dim)
        self.ffn = ConvFFN(d_model, ffn, dropout, gated=gated)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None,
                memory: torch.Tensor | None = None, memory_mask: torch.Tensor | None = None,
                phase: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.drop(self.attn(self.norm1(x, phase), key_mask=mask))
        if self.cross is not None and memory is not None:
            x = x + self.drop(self.cross(self.norm_c(x, phase), memory, key_mask=memory_mask))
        x = x + self.drop(self.ffn(self.norm2(x, phase), mask))
        return x


def downsample_mask(mask: torch.Tensor | None, factor: int) -> torch.Tensor | None:
    """(B, T) frame mask -> (B, T/factor): a step is valid if any of its frames is."""
    if mask is None:
        return None
    b, t = mask.shape
    return mask.reshape(b, t // factor, factor).any(dim=-1)


def upsample_time(x: torch.Tensor, factor: int) -> torch.Tensor:
    """(B, S, D) -> (B, S*factor, D) by repetition (the conv layers after it smooth it)."""
    b, s, d = x.shape
    return x.unsqueeze(2).expand(b, s, factor, d).reshape(b, s * factor, d)
