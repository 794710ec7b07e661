"""What the network reads and writes for a pose: absolute joints, or parent-relative offsets.

`parent_relative` (ModelConfig): every joint is written as its offset from its parent joint
(the neck as itself), so a finger bone is one feature triple instead of the difference of two
absolute fingertip coordinates. Why: with absolute coordinates the reconstruction error of a
fingertip (~0.04 shoulder widths after stage 1) is as large as the bone itself (0.03-0.1), so
the raw output's finger bones were ~100 % off their length and the KALS bone loss could not
move them; as offsets, the bone length is the norm of one output triple. Back to joints is a
fixed linear map (sum of the offsets along the chain from the neck): `ANCESTORS`, a 50 x 50
0/1 matrix, the same in torch, numpy and the ONNX graph.
"""
from __future__ import annotations

import numpy as np

from ..core.skeleton import NECK, NUM_JOINTS, PARENTS

PARENT_INDEX: np.ndarray = np.where(PARENTS < 0, NECK, PARENTS).astype(np.int64)


def _ancestors() -> np.ndarray:
    a = np.zeros((NUM_JOINTS, NUM_JOINTS), dtype=np.float32)
    for j in range(NUM_JOINTS):
        k = j
        while True:
            a[j, k] = 1.0
            if PARENTS[k] < 0:
                break
            k = int(PARENTS[k])
    return a


ANCESTORS: np.ndarray = _ancestors()  # joints = ANCESTORS @ offsets


def to_offsets(joints: np.ndarray) -> np.ndarray:
    """(..., 50, 3) joints -> offsets from the parent (the neck keeps its position)."""
    joints = np.asarray(joints)
    out = joints - joints[..., PARENT_INDEX, :]
    out[..., NECK, :] = joints[..., NECK, :]
    return out


def from_offsets(offsets: np.ndarray) -> np.ndarray:
    """Inverse of `to_offsets`."""
    return np.einsum("jk,...kc->...jc", ANCESTORS, np.asarray(offsets)).astype(np.float32)


def offset_mask(mask: np.ndarray) -> np.ndarray:
    """(..., 50) an offset is known where the joint and its parent are."""
    return mask & mask[..., PARENT_INDEX]


__all__ = ["ANCESTORS", "PARENT_INDEX", "to_offsets", "from_offsets", "offset_mask"]
