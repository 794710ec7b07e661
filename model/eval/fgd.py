"""FGD: Frechet distance of motion features from a small autoencoder trained on the training split.

No pretrained motion autoencoder exists for this skeleton, so one is trained here (seconds on
a CPU): 1-D convolutions over windows of WINDOW frames of the 150 joint coordinates, a
FEATURE_DIM bottleneck (the feature), an MLP decoder back to the window. Features are taken
over sliding windows (stride STRIDE) so a handful of test sequences still gives enough
vectors for a covariance. The trained weights are cached (weights_only-safe state dict) with
a fingerprint of the training sequences, and retrained when the training data changes.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from ...core.sequence import KeypointSequence
from .metrics import feature_statistics, frechet_distance

WINDOW = 32
STRIDE = 8
FEATURE_DIM = 16
IN_DIM = 150


class MotionAutoencoder(nn.Module):
    def __init__(self, hidden: int = 64, feature_dim: int = FEATURE_DIM, window: int = WINDOW):
        super().__init__()
        self.window = window
        self.encoder = nn.Sequential(
            nn.Conv1d(IN_DIM, hidden, 5, padding=2), nn.GELU(),
            nn.Conv1d(hidden, hidden, 4, stride=2, padding=1), nn.GELU(),
            nn.Conv1d(hidden, hidden, 4, stride=2, padding=1), nn.GELU())
        self.to_feature = nn.Linear(hidden, feature_dim)
        self.decoder = nn.Sequential(nn.Linear(feature_dim, 256), nn.GELU(),
                                     nn.Linear(256, window * IN_DIM))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(B, W, 150) -> (B, feature_dim)."""
        h = self.encoder(x.transpose(1, 2)).mean(-1)
        return self.to_feature(h)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encode(x)).view(x.shape[0], self.window, IN_DIM)


def windows(seq: KeypointSequence | np.ndarray, window: int = WINDOW, stride: int = STRIDE
            ) -> np.ndarray:
    """(N, window, 150) sliding windows; a short sequence is padded by holding its last frame."""
    joints = seq.joints if isinstance(seq, KeypointSequence) else np.asarray(seq)
    flat = np.asarray(joints, dtype=np.float32).reshape(len(joints), -1)
    if len(flat) < window:
        flat = np.concatenate([flat, np.repeat(flat[-1:], window - len(flat), 0)])
    starts = range(0, len(flat) - window + 1, stride)
    return np.stack([flat[s:s + window] for s in starts])


def fingerprint(seqs: Sequence[KeypointSequence]) -> str:
    h = hashlib.sha256()
    for s in seqs:
        h.update(str(s.meta.get("id", "")).encode())
        h.update(np.ascontiguousarray(s.joints[:: max(1, s.num_frames // 8)]).tobytes())
    return h.hexdigest()[:16]


def load_or_train(cls, seqs: Sequence[KeypointSequence], path: Path, **train_kwargs: object):
    """`cls.load(path)` if that file was trained on exactly these sequences, else
    `cls.train(seqs, **train_kwargs)` saved over it (a stale or foreign file is retrained)."""
    if path.exists():
        try:
            model = cls.load(path)
            if model.data_fingerprint == fingerprint(seqs):
                return model
        except (ValueError, RuntimeError, KeyError):
            pass
    model = cls.train(seqs, **train_kwargs)
    model.save(path)
    return model


class FGD:
    """Trained autoencoder + the reference mean/std used to standardise inputs."""

    def __init__(self, model: MotionAutoencoder, mean: np.ndarray, std: np.ndarray,
                 data_fingerprint: str = "") -> None:
        self.model = model.eval()
        self.mean = mean.astype(np.float32)
        self.std = std.astype(np.float32)
        self.data_fingerprint = data_fingerprint

    @classmethod
    def train(cls, seqs: Sequence[KeypointSequence], *, steps: int = 600, batch: int = 64,
              seed: int = 0, lr: float = 2e-3) -> "FGD":
        if not seqs:
            raise ValueError("FGD autoencoder needs training sequences")
        torch.manual_seed(seed)
        data = np.concatenate([windows(s, stride=2) for s in seqs])
        mean = data.reshape(-1, IN_DIM).mean(0)
        std = data.reshape(-1, IN_DIM).std(0) + 1e-3
        x_all = torch.from_numpy((data - mean) / std)
        model = MotionAutoencoder()
        opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
        gen = torch.Generator().manual_seed(seed)
        for _ in range(steps):
            idx = torch.randint(0, len(x_all), (min(batch, len(x_all)),), generator=gen)
            x = x_all[idx]
            loss = torch.mean((model(x) - x) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        out = cls(model, mean, std, fingerprint(seqs))
        out.final_loss = float(loss.detach())
        return out

    def features(self, seqs: Sequence[KeypointSequence | np.ndarray]) -> np.ndarray:
        data = np.concatenate([windows(s) for s in seqs])
        with torch.no_grad():
            x = torch.from_numpy((data - self.mean) / self.std)
            return self.model.encode(x).numpy().astype(np.float64)

    def distance(self, generated: Sequence[KeypointSequence | np.ndarray],
                 real: Sequence[KeypointSequence | np.ndarray]) -> float:
        mu1, s1 = feature_statistics(self.features(generated))
        mu2, s2 = feature_statistics(self.features(real))
        return frechet_distance(mu1, s1, mu2, s2)

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"format": "signgen-fgd-ae", "state_dict": self.model.state_dict(),
                    "mean": torch.from_numpy(self.mean), "std": torch.from_numpy(self.std),
                    "fingerprint": self.data_fingerprint}, path)

    @classmethod
    def load(cls, path: str | Path) -> "FGD":
        data = torch.load(Path(path), map_location="cpu", weights_only=True)
        if not isinstance(data, dict) or data.get("format") != "signgen-fgd-ae":
            raise ValueError(f"{path}: not a SignGen FGD autoencoder file")
        model = MotionAutoencoder()
        model.load_state_dict(data["state_dict"])
        return cls(model, data["mean"].numpy(), data["std"].numpy(), data["fingerprint"])

    @classmethod
    def cached(cls, seqs: Sequence[KeypointSequence], path: str | Path, **train_kwargs: object
               ) -> "FGD":
        """Load `path` if it was trained on these sequences, else train and save it."""
        return load_or_train(cls, seqs, Path(path), **train_kwargs)
