"""`KeypointSequence`: frames x 50 joints x 3 in the canonical frame, with confidence and text."""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .skeleton import FPS, NUM_JOINTS


class KeypointError(ValueError):
    """A keypoint file or array is unusable; the message names the file and the problem."""


@dataclasses.dataclass
class KeypointSequence:
    """A skeleton sequence on the primal skeleton.

    joints:     (T, 50, 3) float32, canonical frame (see core.skeleton).
    confidence: (T, 50) float32 in [0, 1]; 0 marks a missing detection (its joint values
                are placeholders and must not be trusted).
    fps:        frames per second of `joints`.
    text, gloss: the sentence and its gloss (space separated), when known.
    meta:       free-form provenance (source file, data set, signer, split ...).
    """

    joints: np.ndarray
    confidence: np.ndarray | None = None
    fps: float = FPS
    text: str = ""
    gloss: str = ""
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        self.joints = np.asarray(self.joints, dtype=np.float32)
        if self.confidence is None:
            self.confidence = np.ones(self.joints.shape[:2], dtype=np.float32)
        self.confidence = np.asarray(self.confidence, dtype=np.float32)
        self.validate()

    def validate(self) -> None:
        """Raise KeypointError unless shapes, values and fps are usable."""
        source = self.meta.get("source", "<array>")
        if self.joints.ndim != 3 or self.joints.shape[1:] != (NUM_JOINTS, 3):
            raise KeypointError(f"{source}: expected joints of shape (T, {NUM_JOINTS}, 3), "
                                f"got {self.joints.shape}")
        if self.joints.shape[0] == 0:
            raise KeypointError(f"{source}: the sequence has no frames")
        if self.confidence.shape != self.joints.shape[:2]:
            raise KeypointError(f"{source}: confidence shape {self.confidence.shape} does not "
                                f"match joints {self.joints.shape[:2]}")
        valid = self.confidence > 0
        if not np.isfinite(self.joints[valid]).all():
            raise KeypointError(f"{source}: NaN or infinite coordinates in confident joints")
        if not (np.isfinite(self.confidence).all() and (self.confidence >= 0).all()
                and (self.confidence <= 1).all()):
            raise KeypointError(f"{source}: confidence must lie in [0, 1]")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise KeypointError(f"{source}: fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    @property
    def mask(self) -> np.ndarray:
        """(T, 50) bool: True where the joint was detected."""
        return self.confidence > 0

    def copy(self, **changes: Any) -> "KeypointSequence":
        """A deep copy, with any fields replaced by `changes`."""
        fields = dict(joints=self.joints.copy(), confidence=self.confidence.copy(),
                      fps=self.fps, text=self.text, gloss=self.gloss, meta=dict(self.meta))
        fields.update(changes)
        return KeypointSequence(**fields)

    def slice_frames(self, start: int, stop: int) -> "KeypointSequence":
        return self.copy(joints=self.joints[start:stop].copy(),
                         confidence=self.confidence[start:stop].copy())
