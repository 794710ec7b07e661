"""Hands out of the torso: the one definition of how an arm is moved clear of the body.

A hand (any of its 21 joints) counts as inside the torso when it is deeper than the KALS
margin in the torso box (`core.kals.torso_depth_of`). The remedy is a forward swing of the
whole arm (elbow, wrist, hand) about the shoulder, around the body's left-right axis: a rigid
rotation, so every bone length and every measured joint angle is kept.

Two callers choose how the swing runs over time, because their ends differ:
* the generator's clean-up (`model.postprocess`) eases each frame's own `needed_swing` in and
  out, since a generated take has no fixed frames to meet;
* an in-between (`planner.joins`) joins two fixed poses, so its swing is one half-sine bump
  over the in-between that leaves both end poses where they are (`clear_with_bump`).
"""
from __future__ import annotations

import numpy as np

from . import kals
from .rotations import axis_angle_matrix
from .skeleton import ARM_JOINTS, HAND_SIZE, HAND_START, SIDES

# Candidate forward swings, weakest first (3 degree steps up to a horizontal arm).
SWING_STEPS = np.radians(np.arange(0.0, 91.0, 3.0))
_EPS = 1e-9


def hand_joints(side: str) -> np.ndarray:
    """The 21 joint indices of one hand."""
    return np.arange(HAND_START[side], HAND_START[side] + HAND_SIZE)


def arm_joints(side: str) -> np.ndarray:
    """Everything a swing about the shoulder carries: elbow, wrist and the hand."""
    _, elbow, wrist = ARM_JOINTS[side]
    return np.concatenate([[elbow, wrist], hand_joints(side)])


def default_margin() -> float:
    """The KALS torso margin (shoulder widths); 0 where the rule is switched off."""
    return kals.DEFAULT_THRESHOLDS.torso_margin or 0.0


def swing_axis(joints: np.ndarray) -> np.ndarray:
    """(T, 3) the body's left->right shoulder axis: by the right-hand rule a positive swing
    about it lifts a hanging arm forwards (+z, the facing direction)."""
    axis = joints[:, ARM_JOINTS["right"][0]] - joints[:, ARM_JOINTS["left"][0]]
    return axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)


def _rotate(points: np.ndarray, pivot: np.ndarray, axis: np.ndarray,
            angle: np.ndarray) -> np.ndarray:
    """(..., T, N, 3) points turned about the (T, 3) axis through the (T, 3) pivot by (...,
    T) angles."""
    angle = np.asarray(angle, dtype=np.float64)
    turn = axis_angle_matrix(np.broadcast_to(axis, angle.shape + (3,)), angle)  # (..., T, 3, 3)
    return pivot[:, None] + np.einsum("...tij,...tnj->...tni", turn, points - pivot[:, None])


def swing_arm(joints: np.ndarray, side: str, angles: np.ndarray) -> np.ndarray:
    """A copy of (T, 50, 3) `joints` with `side`'s arm swung forward by (T,) radians."""
    out = np.array(joints, dtype=np.float64)
    moved = arm_joints(side)
    shoulder = ARM_JOINTS[side][0]
    out[:, moved] = _rotate(out[:, moved], out[:, shoulder], swing_axis(out), np.asarray(angles))
    return out


def hand_inside(joints: np.ndarray, side: str, margin: float,
                excused: np.ndarray | None = None) -> np.ndarray:
    """(T,) a joint of `side`'s hand is deeper than `margin` in the torso box. `excused` (21,)
    marks joints allowed inside (an in-between's end poses already have them there)."""
    left, right = joints[:, ARM_JOINTS["left"][0]], joints[:, ARM_JOINTS["right"][0]]
    inside = kals.torso_depth_of(joints[:, hand_joints(side)], left, right) > margin
    if excused is not None:
        inside &= ~excused
    return inside.any(axis=-1)


def needed_swing(joints: np.ndarray, side: str, margin: float,
                 excused: np.ndarray | None = None) -> np.ndarray:
    """(T,) the weakest `SWING_STEPS` swing that takes `side`'s hand out of the torso box in
    each frame (0 where it is outside; the strongest step where none clears)."""
    joints = np.asarray(joints, dtype=np.float64)
    needed = np.zeros(joints.shape[0])
    inside = hand_inside(joints, side, margin, excused)
    if not inside.any():
        return needed
    sub = joints[inside]
    shoulder = ARM_JOINTS[side][0]
    hand = hand_joints(side)
    # every candidate at once for the frames that need one: (S, F, 21, 3)
    swung = _rotate(sub[None, :, hand], sub[:, shoulder], swing_axis(sub),
                    np.broadcast_to(SWING_STEPS[:, None], (SWING_STEPS.size, sub.shape[0])))
    left, right = sub[:, ARM_JOINTS["left"][0]], sub[:, ARM_JOINTS["right"][0]]
    deep = kals.torso_depth_of(swung, left, right) > margin
    if excused is not None:
        deep &= ~excused
    clear = ~deep.any(axis=-1)  # (S, F)
    needed[inside] = SWING_STEPS[np.where(clear.any(axis=0), clear.argmax(axis=0),
                                          SWING_STEPS.size - 1)]
    return needed


def clear_with_bump(joints: np.ndarray, side: str, margin: float,
                    excused: np.ndarray | None = None) -> np.ndarray:
    """`joints` (an in-between, (T, 50, 3)) with `side`'s arm swung by one half-sine bump
    (zero at the fixed poses just before and after it): the weakest bump (amplitude from
    `SWING_STEPS`) that leaves no frame with the hand inside; if none does, the one that leaves
    the fewest.

    Half-sine rather than sin^2: on the 89 fingerspelled names of the 20 alphabets (tests/
    test_lexicon_joins.py) it leaves 22 in-between frames with a hand inside instead of 69, and fewer
    joins above their speed cap (2 vs 6); the sin^2 bump is too weak near the ends."""
    joints = np.asarray(joints, dtype=np.float64)

    def count(trial: np.ndarray) -> int:
        return int(hand_inside(trial, side, margin, excused).sum())

    best, best_count = joints, count(joints)
    if best_count == 0:
        return joints
    t = (np.arange(joints.shape[0]) + 1) / (joints.shape[0] + 1)
    bump = np.sin(np.pi * t)
    for amplitude in SWING_STEPS[1:]:
        trial = swing_arm(joints, side, amplitude * bump)
        trial_count = count(trial)
        if trial_count < best_count:
            best, best_count = trial, trial_count
        if trial_count == 0:
            break
    return best


def ease_in_out(needed: np.ndarray, pad: int = 5, sigma: float = 2.5) -> np.ndarray:
    """(T,) per-frame swings widened by `pad` frames each way and smoothed (never below what a
    frame needs), so the arm eases out of and back to its own path instead of popping."""
    padded = np.pad(needed, pad, mode="constant")
    widened = np.lib.stride_tricks.sliding_window_view(padded, 2 * pad + 1).max(axis=-1)
    half = int(np.ceil(2.4 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    smooth = np.convolve(np.pad(widened, half, mode="edge"), kernel, mode="valid")
    return np.maximum(smooth, needed)


def keep_hands_out(joints: np.ndarray, margin: float | None = None) -> np.ndarray:
    """(T, 50, 3) with each arm swung forward, eased per frame, just enough that no hand joint
    is inside the torso box deeper than `margin` (default: the KALS margin)."""
    margin = default_margin() if margin is None else margin
    out = np.array(joints, dtype=np.float64)
    for side in SIDES:
        for _ in range(3):  # an eased swing can carry a neighbouring frame's hand in: again
            needed = needed_swing(out, side, margin)
            if not needed.any():
                break
            out = swing_arm(out, side, ease_in_out(needed))
    return out


__all__ = ["SWING_STEPS", "arm_joints", "clear_with_bump", "default_margin", "ease_in_out",
           "hand_inside", "hand_joints", "keep_hands_out", "needed_swing", "swing_arm",
           "swing_axis"]
