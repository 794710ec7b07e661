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


def _clamp_direction(u: np.ndarray, v: np.ndarray, low: np.ndarray | float,
                     high: np.ndarray | float) -> np.ndarray:
    """Unit directions v (..., 3) turned towards/away from u (..., 3) so angle(u, v) is in
    [low, high] degrees (low/high broadcast against v's leading axes: one per joint)."""
    u, v = _unit(u), _unit(v)
    cos = np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    target = np.clip(angle, low, high)
    fix = np.abs(target - angle) > 1e-9
    if not fix.any():
        return v
    perp = v - cos[..., None] * u
    norm = np.linalg.norm(perp, axis=-1, keepdims=True)
    fallback = np.cross(u, np.array([0.0, 0.0, 1.0]))  # v (anti)parallel to u: any normal
    perp = np.where(norm > 1e-6, perp / np.maximum(norm, _EPS), _unit(fallback))
    t = np.radians(target)[..., None]
    turned = np.cos(t) * u + np.sin(t) * perp
    return np.where(fix[..., None], turned, v)


def _levels() -> list[dict[str, np.ndarray]]:
    """The skeleton's joints by depth below the root: a level's joints depend only on
    earlier levels, so each level is placed in a few batched operations (not joint by joint).
    Per level: zero-length links (`zc`, `zp`), hinge joints (`hc`, `hp`, `hg`, `hcol`) and
    the rest (`pc`, `pp`)."""
    depth = np.zeros(NUM_JOINTS, dtype=int)
    for c in range(NUM_JOINTS):  # parents precede children
        p = int(PARENTS[c])
        depth[c] = 0 if p < 0 else depth[p] + 1
    levels = []
    for d in range(1, int(depth.max()) + 1):
        kids = [c for c in range(NUM_JOINTS) if depth[c] == d]
        zero = [c for c in kids if (int(PARENTS[c]), c) in ZERO_LENGTH_LINKS]
        hinge = [c for c in kids if c in _HINGES and c not in zero]
        plain = [c for c in kids if c not in zero and c not in hinge]
        levels.append({
            "zc": np.array(zero, int), "zp": np.array([PARENTS[c] for c in zero], int),
            "hc": np.array(hinge, int), "hp": np.array([PARENTS[c] for c in hinge], int),
            "hg": np.array([_HINGES[c][1] for c in hinge], int),
            "hcol": np.array([_HINGES[c][0] for c in hinge], int),
            "pc": np.array(plain, int), "pp": np.array([PARENTS[c] for c in plain], int)})
    return levels


_LEVELS = _levels()
_CHILD_BONE = {c: i for i, (_p, c) in enumerate(BONES)}


def kinematic_cleanup(joints: np.ndarray, reference: np.ndarray | None = None,
                      limits: np.ndarray | None = None) -> np.ndarray:
    """(T, 50, 3) -> (T, 50, 3) with every bone at its reference length (default: the
    per-sequence median) and elbow/finger angles inside `limits` (default anatomical).

    Walks the skeleton level by level from the root (see `_levels`); every joint gets exactly
    the arithmetic of a joint-by-joint walk (tests/test_model_postprocess.py compares)."""
    joints = np.asarray(joints, dtype=np.float64)
    reference = kin.reference_bone_lengths(joints) if reference is None else reference
    limits = kin.limits_array() if limits is None else np.asarray(limits, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    out = joints.copy()
    for level in _LEVELS:
        zc, zp = level["zc"], level["zp"]
        if zc.size:  # hand root on the wrist: keep the detectors' offset
            out[:, zc] = out[:, zp] + (joints[:, zc] - joints[:, zp])
        hc, hp = level["hc"], level["hp"]
        if hc.size:
            lim = limits[level["hcol"]]
            direction = _clamp_direction(out[:, hp] - out[:, level["hg"]],
                                         joints[:, hc] - joints[:, hp], lim[:, 0], lim[:, 1])
            length = reference[[_CHILD_BONE[c] for c in hc]][:, None]
            out[:, hc] = out[:, hp] + _unit(direction) * length
        pc, pp = level["pc"], level["pp"]
        if pc.size:
            length = reference[[_CHILD_BONE[c] for c in pc]][:, None]
            out[:, pc] = out[:, pp] + _unit(joints[:, pc] - joints[:, pp]) * length
    return out.astype(np.float32)
