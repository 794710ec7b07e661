"""Nearest-neighbour vector quantisation with straight-through gradients and an EMA codebook.

The codebook is not trained by gradient: it follows the exponential moving average (decay
0.99) of the encoder outputs assigned to each code. Every `revive_every` updates, codes used
less than once since the last check are reset to random encoder outputs of the current batch
(dead-code revival). The encoder is pulled towards its codes by the commitment loss
beta * ||z - sg(q)||^2.
"""
from __future__ import annotations

import dataclasses

import torch
from torch import nn
import torch.distributed as dist
import torch.nn.functional as F


@dataclasses.dataclass
class VQOutput:
    quantized: torch.Tensor   # (B, S, C) straight-through: forward = code, backward = identity
    indices: torch.Tensor     # (B, S) int64
    commit_loss: torch.Tensor  # scalar, beta * ||z - sg(q)||^2 over valid steps
    entropy: torch.Tensor     # scalar, entropy (nats) of the soft code-usage distribution
    perplexity: torch.Tensor  # scalar, exp(entropy of hard usage), no gradient


class VectorQuantizer(nn.Module):
    def __init__(self, num_codes: int, dim: int, decay: float = 0.99, beta: float = 0.25,
                 revive_every: int = 50, eps: float = 1e-5) -> None:
        super().__init__()
        self.num_codes, self.dim = num_codes, dim
        self.decay, self.beta, self.revive_every, self.eps = decay, beta, revive_every, eps
        embedding = torch.randn(num_codes, dim) * 0.1
        self.register_buffer("embedding", embedding)
        self.register_buffer("cluster_size", torch.ones(num_codes))
        self.register_buffer("embed_sum", embedding.clone())
        self.register_buffer("usage", torch.zeros(num_codes))   # hits since the last revival
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.update_codebook = True  # the trainer switches it off while the HLC is frozen
        self.last_revived = 0

    def distances(self, flat: torch.Tensor, embedding: torch.Tensor | None = None) -> torch.Tensor:
        """(N, K) squared distances of (N, C) vectors to every code."""
        emb = self.embedding if embedding is None else embedding
        return (flat.pow(2).sum(-1, keepdim=True) - 2.0 * flat @ emb.t()
                + emb.pow(2).sum(-1)[None, :])

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        """(..., C) code vectors for integer indices (...)."""
        return F.embedding(indices, self.embedding)

    def lookup_soft(self, weights: torch.Tensor) -> torch.Tensor:
        """(..., C) from one-hot or soft (..., K) weights: ONNX-friendly code lookup."""
        return weights @ self.embedding

    def forward(self, z: torch.Tensor, mask: torch.Tensor | None = None) -> VQOutput:
        b, s, c = z.shape
        flat = z.reshape(-1, c)
        valid = (torch.ones(b * s, dtype=torch.bool, device=z.device) if mask is None
                 else mask.reshape(-1))
        dist_ = self.distances(flat.detach().float())
        indices = dist_.argmin(dim=-1)
        q = self.lookup(indices).to(z.dtype)
        vmask = valid.to(z.dtype).unsqueeze(-1)
        denom = vmask.sum().clamp_min(1.0) * c
        commit = self.beta * ((flat - q.detach()).pow(2) * vmask).sum() / denom
        # soft usage (differentiable wrt the encoder) for the entropy bonus
        # (a copy of the codebook: the EMA update below changes it in place)
        soft = torch.softmax(-self.distances(flat.float(), self.embedding.clone()), dim=-1)
        avg = (soft * vmask).sum(0) / vmask.sum().clamp_min(1.0)
        entropy = -(avg * torch.log(avg + 1e-10)).sum()
        with torch.no_grad():
            hard = torch.bincount(indices[valid], minlength=self.num_codes).float()
            p = hard / hard.sum().clamp_min(1.0)
            perplexity = torch.exp(-(p * torch.log(p + 1e-10)).sum())
        if self.training and self.update_codebook:
            self._ema_update(flat.detach().float()[valid], indices[valid])
        quantized = flat + (q - flat).detach()
        return VQOutput(quantized.reshape(b, s, c), indices.reshape(b, s), commit, entropy,
                        perplexity)

    @torch.no_grad()
    def _ema_update(self, flat: torch.Tensor, indices: torch.Tensor) -> None:
        onehot = F.one_hot(indices, self.num_codes).float()
        counts = onehot.sum(0)
        sums = onehot.t() @ flat
        if dist.is_available() and dist.is_initialized():  # same codebook on every rank
            dist.all_reduce(counts)
            dist.all_reduce(sums)
        self.cluster_size.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.embed_sum.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        n = self.cluster_size.sum()
        size = (self.cluster_size + self.eps) / (n + self.num_codes * self.eps) * n
        self.embedding.copy_(self.embed_sum / size.unsqueeze(-1))
        self.usage.add_(counts)
        self.updates.add_(1)
        if self.revive_every and int(self.updates) % self.revive_every == 0:
            self._revive(flat)

    @torch.no_grad()
    def _revive(self, flat: torch.Tensor) -> None:
        dead = self.usage < 1.0
        n_dead = int(dead.sum())
        self.last_revived = n_dead
        if n_dead and flat.shape[0]:
            pick = torch.randint(0, flat.shape[0], (n_dead,), device=flat.device)
            fresh = flat[pick] + 1e-3 * torch.randn_like(flat[pick])
            if dist.is_available() and dist.is_initialized():
                dist.broadcast(fresh, src=0)
            self.embedding[dead] = fresh
            self.embed_sum[dead] = fresh
            self.cluster_size[dead] = 1.0
        self.usage.zero_()
