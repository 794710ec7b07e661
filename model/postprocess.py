"""Kinematic clean-up of generated joints: bone lengths and hinge-angle limits (an IK-style
projection, the "physical clean-up" the spec takes from UnifiedGesture).

Walking the skeleton from the neck outwards, every bone keeps the direction the network
predicted but gets its reference length (the per-sequence median, KALS' reference), and at
the elbows and finger/thumb joints the outgoing segment is turned (in the plane of the two
segments) just enough to bring the angle inside `core.kinematics` limits. Wrist flexion and
deviation (signed, measured in the palm frame) are left as predicted.
"""
from __future__ import annotations

import numpy as np

from ..core import kinematics as kin
from ..core.skeleton import (ARM_JOINTS, BONES, FINGER_CHAINS, HAND_START, NUM_JOINTS, PARENTS,
                             SIDES, ZERO_LENGTH_LINKS)

_EPS = 1e-8


def _hinges() -> dict[int, tuple[int, int]]:
    """child joint -> (angle column in ANGLE_NAMES, grandparent joint) for the unsigned angles."""
    names = {n: i for i, n in enumerate(kin.ANGLE_NAMES)}
    out: dict[int, tuple[int, int]] = {}
    for side in SIDES:
        shoulder, elbow, wrist = ARM_JOINTS[side]
        out[wrist] = (names[f"{side}_elbow_flexion"], shoulder)
        root = HAND_START[side]
        for finger, chain in FINGER_CHAINS.items():
            joints = ("cmc", "mcp", "ip") if finger == "thumb" else ("mcp", "pip", "dip")
            points = [root] + [root + local for local in chain]
            for k, jn in enumerate(joints):
                out[points[k + 2]] = (names[f"{side}_{finger}_{jn}"], points[k])
    return out


_HINGES = _hinges()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


def _clamp_direction(u: np.ndarray, v: np.ndarray, low: float, high: float) -> np.ndarray:
    """Unit directions v (T,3) turned towards/away from u (T,3) so angle(u, v) is in
    [low, high] degrees."""
    u, v = _unit(u), _unit(v)
    cos = np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    target = np.clip(angle, low, high)
    fix = np.abs(target - angle) > 1e-9
    if not fix.any():
        return v
    perp = v - cos[:, None] * u
    norm = np.linalg.norm(perp, axis=-1, keepdims=True)
    fallback = np.cross(u, np.array([0.0, 0.0, 1.0]))  # v (anti)parallel to u: any normal
    perp = np.where(norm > 1e-6, perp / np.maximum(norm, _EPS), _unit(fallback))
    t = np.radians(target)[:, None]
    turned = np.cos(t) * u + np.sin(t) * perp
    return np.where(fix[:, None], turned, v)


def kinematic_cleanup(joints: np.ndarray, reference: np.ndarray | None = None,
                      limits: np.ndarray | None = None) -> np.ndarray:
    """(T, 50, 3) -> (T, 50, 3) with every bone at its reference length (default: the
    per-sequence median) and elbow/finger angles inside `limits` (default anatomical)."""
    joints = np.asarray(joints, dtype=np.float64)
    reference = kin.reference_bone_lengths(joints) if reference is None else reference
    limits = kin.limits_array() if limits is None else np.asarray(limits, dtype=np.float64)
    length = {c: float(ref) for (p, c), ref in zip(BONES, reference)}
    out = joints.copy()
    for c in range(NUM_JOINTS):  # parents precede children (the nose hangs off the root)
        p = int(PARENTS[c])
        if p < 0:
            continue
        if (p, c) in ZERO_LENGTH_LINKS:  # hand root on the wrist: keep the detectors' offset
            out[:, c] = out[:, p] + (joints[:, c] - joints[:, p])
            continue
        direction = joints[:, c] - joints[:, p]
        if c in _HINGES:
            column, g = _HINGES[c]
            direction = _clamp_direction(out[:, p] - out[:, g], direction, *limits[column])
        out[:, c] = out[:, p] + _unit(direction) * length[c]
    return out.astype(np.float32)
