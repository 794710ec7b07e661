"""Kinematic measurements shared by the KALS losses, the KALS check and the retargeter.

One numpy implementation, vectorised over frames: every function takes joints of shape
(..., 50, 3) in the canonical frame (see core.skeleton) and returns arrays over the leading axes.
The torch losses in model/ re-express exactly these definitions (same bones, same angle list,
same limits) so a number means the same thing in training and in the Blender check.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .skeleton import (ARM_JOINTS, BONES, FINGER_CHAINS, HAND_START, MIRROR_INDEX, NUM_BONES,
                       SIDES)

_EPS = 1e-8


def bone_vectors(joints: np.ndarray) -> np.ndarray:
    """(..., B, 3) child minus parent for every bone in `BONES`."""
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.array([p for p, _ in BONES])
    children = np.array([c for _, c in BONES])
    return joints[..., children, :] - joints[..., parents, :]


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(..., B) Euclidean length of every bone in `BONES`."""
    return np.linalg.norm(bone_vectors(joints), axis=-1)


def bone_mask(mask: np.ndarray) -> np.ndarray:
    """(..., B) True where both ends of a bone were detected, from a (..., 50) joint mask."""
    mask = np.asarray(mask, dtype=bool)
    parents = np.array([p for p, _ in BONES])
    children = np.array([c for _, c in BONES])
    return mask[..., parents] & mask[..., children]


def reference_bone_lengths(joints: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(B,) per-sequence median bone length over frames where the bone was seen.

    The median (not the mean) is KALS's reference: it ignores the detector's outlier frames.
    A bone never seen gets NaN.
    """
    lengths = bone_lengths(joints)  # (T, B)
    if mask is None:
        return np.median(lengths, axis=0)
    seen = bone_mask(mask)
    reference = np.full(NUM_BONES, np.nan)
    for b in range(NUM_BONES):
        if seen[:, b].any():
            reference[b] = np.median(lengths[seen[:, b], b])
    return reference


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


def _angle_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unsigned angle in degrees between (..., 3) vectors (0 = same direction)."""
    cos = np.clip(np.sum(_unit(u) * _unit(v), axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


@dataclasses.dataclass(frozen=True)
class AngleLimit:
    """Anatomical range of one measured angle, in degrees, with where the numbers come from."""
    low: float
    high: float
    source: str


_AAOS = ("AAOS, Joint Motion: Method of Measuring and Recording (1965); "
         "Greene & Heckman, The Clinical Measurement of Joint Motion (AAOS 1994)")
# Finger joints are measured as the unsigned angle between consecutive segments, so they
# also absorb abduction: limits are the flexion ranges plus the extension/abduction the same
# source gives (MCP extension 45, DIP extension 10), never below 0.
_FINGER_LIMITS = {
    "mcp": AngleLimit(0.0, 90.0 + 20.0, _AAOS + ": MCP flexion 90, abduction ~20"),
    "pip": AngleLimit(0.0, 100.0, _AAOS + ": PIP flexion 100"),
    "dip": AngleLimit(0.0, 90.0, _AAOS + ": DIP flexion 90"),
}
_THUMB_LIMITS = {
    "cmc": AngleLimit(0.0, 80.0, "Kapandji, The Physiology of the Joints vol. 1: trapeziometacarpal "
                                 "flexion/abduction arc up to ~80 measured from the wrist"),
    "mcp": AngleLimit(0.0, 50.0 + 10.0, _AAOS + ": thumb MCP flexion 50, hyperextension ~10"),
    "ip": AngleLimit(0.0, 80.0 + 10.0, _AAOS + ": thumb IP flexion 80, hyperextension ~10"),
}
_FINGER_JOINT_NAMES = ("mcp", "pip", "dip")
_THUMB_JOINT_NAMES = ("cmc", "mcp", "ip")


def _angle_definitions() -> list[tuple[str, str, int]]:
    """(angle name, kind, joint index where the angle sits), in the fixed `ANGLE_NAMES` order."""
    defs: list[tuple[str, str, int]] = []
    for side in SIDES:
        defs.append((f"{side}_elbow_flexion", "elbow", ARM_JOINTS[side][1]))
        wrist = HAND_START[side]
        defs.append((f"{side}_wrist_flexion", "wrist_flexion", wrist))
        defs.append((f"{side}_wrist_deviation", "wrist_deviation", wrist))
        for finger, chain in FINGER_CHAINS.items():
            names = _THUMB_JOINT_NAMES if finger == "thumb" else _FINGER_JOINT_NAMES
            for joint_name, local in zip(names, chain[:3]):
                defs.append((f"{side}_{finger}_{joint_name}", f"{finger}_{joint_name}",
                             wrist + local))
    return defs


_ANGLE_DEFS = _angle_definitions()
ANGLE_NAMES: tuple[str, ...] = tuple(name for name, _, _ in _ANGLE_DEFS)
# The joint each angle is measured at (the joint an animator would blame).
ANGLE_JOINTS: np.ndarray = np.array([joint for _, _, joint in _ANGLE_DEFS])
NUM_ANGLES = len(ANGLE_NAMES)


def _limit_for(kind: str) -> AngleLimit:
    if kind == "elbow":
        return AngleLimit(0.0, 150.0, _AAOS + ": elbow flexion 0-150 (also the thesis' example)")
    if kind == "wrist_flexion":
        return AngleLimit(-70.0, 80.0, _AAOS + ": wrist extension 70, flexion 80")
    if kind == "wrist_deviation":
        return AngleLimit(-30.0, 20.0, _AAOS + ": ulnar deviation 30 (negative), radial 20")
    finger, joint = kind.split("_")
    return (_THUMB_LIMITS if finger == "thumb" else _FINGER_LIMITS)[joint]


# Anatomical limits in ANGLE_NAMES order.
ANATOMICAL_LIMITS: tuple[AngleLimit, ...] = tuple(_limit_for(kind) for _, kind, _ in _ANGLE_DEFS)


def limits_array(limits: tuple[AngleLimit, ...] = ANATOMICAL_LIMITS) -> np.ndarray:
    """(A, 2) low/high in degrees."""
    return np.array([[lim.low, lim.high] for lim in limits], dtype=np.float64)


def palm_frame(joints: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal palm axes of one hand: (along, radial, palmar), each (..., 3).

    along  = wrist -> middle MCP (towards the fingers)
    radial = from the pinky MCP towards the index MCP, made orthogonal to `along`
    palmar = out of the palm (the side the fingers curl to), for either hand
    """
    joints = np.asarray(joints, dtype=np.float64)
    root = HAND_START[side]
    wrist = joints[..., root, :]
    along = _unit(joints[..., root + 9, :] - wrist)
    across = joints[..., root + 5, :] - joints[..., root + 17, :]
    radial = _unit(across - np.sum(across * along, axis=-1, keepdims=True) * along)
    # right hand: palmar = radial x along; the left hand is its mirror image.
    palmar = np.cross(radial, along) if side == "right" else np.cross(along, radial)
    return along, radial, palmar


def wrist_angles(forearm: np.ndarray, along: np.ndarray, radial: np.ndarray,
                 palmar: np.ndarray) -> np.ndarray:
    """(..., 2) wrist flexion and deviation (degrees) of a forearm direction (elbow -> wrist,
    any length) seen in a palm frame (`palm_frame` axes): flexion > 0 towards the palm,
    deviation > 0 towards the thumb. The one definition (KALS, the retargeter's wrist limit)."""
    forearm = _unit(np.asarray(forearm, dtype=np.float64))
    cos_part = np.sum(forearm * along, axis=-1)
    return np.degrees(np.stack([np.arctan2(-np.sum(forearm * palmar, axis=-1), cos_part),
                                np.arctan2(-np.sum(forearm * radial, axis=-1), cos_part)], axis=-1))


def joint_angles(joints: np.ndarray) -> np.ndarray:
    """(..., A) angles in degrees, in `ANGLE_NAMES` order.

    elbow flexion: angle between upper arm and forearm (0 = straight arm).
    wrist flexion / deviation: signed, forearm direction seen in the palm frame
        (flexion > 0 towards the palm, deviation > 0 towards the thumb).
    finger and thumb joints: unsigned angle between consecutive segments (0 = straight).
    """
    joints = np.asarray(joints, dtype=np.float64)
    out = np.empty(joints.shape[:-2] + (NUM_ANGLES,), dtype=np.float64)
    column = 0
    for side in SIDES:
        shoulder, elbow, wrist_arm = ARM_JOINTS[side]
        upper = joints[..., elbow, :] - joints[..., shoulder, :]
        fore = joints[..., wrist_arm, :] - joints[..., elbow, :]
        out[..., column] = _angle_between(upper, fore)
        out[..., column + 1:column + 3] = wrist_angles(fore, *palm_frame(joints, side))
        column += 3
        root = HAND_START[side]
        for chain in FINGER_CHAINS.values():
            points = [root] + [root + local for local in chain]
            for k in range(3):
                a, b, c = points[k], points[k + 1], points[k + 2]
                out[..., column] = _angle_between(joints[..., b, :] - joints[..., a, :],
                                                  joints[..., c, :] - joints[..., b, :])
                column += 1
    return out


def angle_violations(angles: np.ndarray, limits: np.ndarray | None = None) -> np.ndarray:
    """(..., A) degrees outside the limits (0 inside), from `joint_angles` output."""
    limits = limits_array() if limits is None else np.asarray(limits, dtype=np.float64)
    return np.maximum(angles - limits[:, 1], 0.0) + np.maximum(limits[:, 0] - angles, 0.0)


def refine_limits(angles: np.ndarray, valid: np.ndarray | None = None,
                  percentiles: tuple[float, float] = (1.0, 99.0),
                  base: np.ndarray | None = None) -> np.ndarray:
    """(A, 2) anatomical limits widened to cover the given percentiles of observed angles.

    The thesis refines anatomical limits with training-data percentiles; widening (never
    narrowing) keeps real signing valid while still catching what no signer did.
    `angles` is (N, A); `valid` (N, A) marks trustworthy measurements.
    """
    base = limits_array() if base is None else np.asarray(base, dtype=np.float64)
    refined = base.copy()
    angles = np.asarray(angles, dtype=np.float64).reshape(-1, NUM_ANGLES)
    valid = np.ones_like(angles, dtype=bool) if valid is None else np.asarray(valid).reshape(angles.shape)
    for a in range(NUM_ANGLES):
        seen = angles[valid[:, a], a]
        if seen.size:
            low, high = np.percentile(seen, percentiles)
            refined[a, 0] = min(refined[a, 0], low)
            refined[a, 1] = max(refined[a, 1], high)
    return refined


def angle_mask(mask: np.ndarray) -> np.ndarray:
    """(..., A) True where every joint an angle depends on was detected."""
    mask = np.asarray(mask, dtype=bool)
    out = np.empty(mask.shape[:-1] + (NUM_ANGLES,), dtype=bool)
    column = 0
    for side in SIDES:
        shoulder, elbow, wrist_arm = ARM_JOINTS[side]
        root = HAND_START[side]
        palm = mask[..., [root, root + 5, root + 9, root + 17]].all(axis=-1)
        out[..., column] = mask[..., [shoulder, elbow, wrist_arm]].all(axis=-1)
        out[..., column + 1] = out[..., column + 2] = palm & mask[..., elbow] & mask[..., wrist_arm]
        column += 3
        for chain in FINGER_CHAINS.values():
            points = [root] + [root + local for local in chain]
            for k in range(3):
                out[..., column] = mask[..., points[k:k + 3]].all(axis=-1)
                column += 1
    return out


def symmetry_error(joints: np.ndarray) -> np.ndarray:
    """(..., 50) distance between each joint and its sagittal mirror partner's reflection.

    Zero for a perfectly mirror-symmetric (two-handed symmetric) pose; nose and neck are
    compared with their own reflection.
    """
    joints = np.asarray(joints, dtype=np.float64)
    reflected = joints[..., MIRROR_INDEX, :].copy()
    reflected[..., 0] *= -1.0
    return np.linalg.norm(reflected - joints, axis=-1)


def speed(joints: np.ndarray) -> np.ndarray:
    """(T-1,) mean joint speed per frame step (canonical units per frame)."""
    joints = np.asarray(joints, dtype=np.float64)
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).mean(axis=-1)


def jerk(joints: np.ndarray, fps: float = 25.0) -> float:
    """Mean norm of the third time difference (per-frame units, as the thesis reports)."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape[0] < 4:
        return 0.0
    return float(np.linalg.norm(np.diff(joints, n=3, axis=0), axis=-1).mean())
