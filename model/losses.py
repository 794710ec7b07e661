"""Loss terms of the HLC objective that are not KALS or RTP: reconstruction and HSIC."""
from __future__ import annotations

import torch


def masked_mse(pred: torch.Tensor, target: torch.Tensor, joint_mask: torch.Tensor | None,
               coord_weight: torch.Tensor | None = None) -> torch.Tensor:
    """||X - X_hat||^2 averaged over detected joints; pred/target (B, T, J, 3), mask (B, T, J);
    coord_weight (B, 3) drops coordinates a sample does not have (z of 2D footage)."""
    sq = (pred - target) ** 2
    if coord_weight is not None:
        sq = sq * coord_weight[:, None, None, :].to(sq.dtype)
        per_joint = coord_weight.sum(-1)[:, None, None].to(sq.dtype).expand(sq.shape[:-1])
    else:
        per_joint = torch.full(sq.shape[:-1], 3.0, dtype=sq.dtype, device=sq.device)
    err = sq.sum(-1)
    m = (torch.ones_like(err) if joint_mask is None else joint_mask.to(err.dtype))
    return (err * m).sum() / (per_joint * m).sum().clamp_min(1.0)


def _gaussian_gram(x: torch.Tensor) -> torch.Tensor:
    d = torch.cdist(x, x).pow(2)
    with torch.no_grad():  # median heuristic for the bandwidth
        off = d[~torch.eye(d.shape[0], dtype=torch.bool, device=d.device)]
        sigma2 = off.median().clamp_min(1e-6) if off.numel() else torch.tensor(1.0)
    return torch.exp(-d / (2.0 * sigma2))


def hsic(a: torch.Tensor, b: torch.Tensor, max_samples: int = 256,
         generator: torch.Generator | None = None) -> torch.Tensor:
    """Biased HSIC estimate (Gretton et al. 2005) between paired samples a (N, Da), b (N, Db)
    with Gaussian kernels: tr(K H L H) / (n - 1)^2. Zero iff independent (in the limit)."""
    n = a.shape[0]
    if n < 4:
        return a.new_zeros(())
    if n > max_samples:
        idx = torch.randperm(n, generator=generator, device="cpu")[:max_samples].to(a.device)
        a, b = a[idx], b[idx]
        n = max_samples
    k = _gaussian_gram(a.float())
    l = _gaussian_gram(b.float())
    h = torch.eye(n, device=a.device) - 1.0 / n
    return torch.trace(k @ h @ l @ h) / (n - 1) ** 2
