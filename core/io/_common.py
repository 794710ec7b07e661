"""Helpers shared by the readers: build a checked sequence, normalise it."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..cleaning import normalise as normalise_sequence
from ..sequence import KeypointError, KeypointSequence


def build_sequence(joints: np.ndarray, confidence: np.ndarray, *, fps: float, source: Path | str,
                   fmt: str, normalise: bool, text: str = "", gloss: str = "",
                   meta: dict[str, Any] | None = None) -> KeypointSequence:
    """A validated KeypointSequence from raw canonical-axis arrays; placeholders zeroed.

    Non-finite coordinates of a joint marked as detected are an error (never silently
    dropped): the file is broken, not merely incomplete.
    """
    joints = np.asarray(joints, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    if joints.shape[0] == 0:
        raise KeypointError(f"{source}: no frames")
    if not np.isfinite(confidence).all():
        raise KeypointError(f"{source}: NaN or infinite confidence values")
    detected = confidence > 0
    bad = detected & ~np.isfinite(joints).all(axis=-1)
    if bad.any():
        frame, joint = np.argwhere(bad)[0]
        raise KeypointError(f"{source}: NaN or infinite coordinates ({int(bad.sum())} points, "
                            f"first at frame {int(frame)}, joint {int(joint)})")
    joints = np.where(detected[..., None], joints, 0.0)
    full_meta = {"source": str(source), "format": fmt}
    full_meta.update(meta or {})
    seq = KeypointSequence(joints=joints.astype(np.float32),
                           confidence=np.clip(confidence, 0.0, 1.0).astype(np.float32),
                           fps=float(fps), text=text, gloss=gloss, meta=full_meta)
    return normalise_sequence(seq) if normalise else seq


def require_file(path: Path) -> None:
    if not path.exists():
        raise KeypointError(f"{path}: no such file")
    if not path.is_file():
        raise KeypointError(f"{path}: not a file")
    if path.stat().st_size == 0:
        raise KeypointError(f"{path}: the file is empty")
