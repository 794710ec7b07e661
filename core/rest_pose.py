"""The neutral rest pose (arms hanging, hands lowered, fingers relaxed) and easing a take into
and out of it, so every take starts and ends at rest.

Pure numpy on the primal skeleton (core.skeleton): a pose is the unit direction of every bone
of BONES; `forward_kinematics` rebuilds joints from the neck with given bone lengths (hand
roots on their arm's wrist). `ease_to_rest` puts `hold` frames of the rest pose at both ends of
a take and, in between, an eased transition (smoothstep in time; every joint's offset from its
parent turns along a great circle and changes length linearly), long enough that no joint moves
faster than the take's own 99th-percentile speed.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .skeleton import (ARM_JOINTS, BONES, HAND_SIZE, HAND_START, L_SHOULDER, MIRROR_INDEX, NECK,
                       NOSE, NUM_BONES, NUM_JOINTS, PARENTS, R_SHOULDER)

_EPS = 1e-9
_CHILD_BONE = {c: b for b, (_, c) in enumerate(BONES)}
_HAND_ROOTS = frozenset(HAND_START.values())


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


# Right side; the left is its mirror image. Arm hanging, slightly forward; hand relaxed, palm
# towards the thigh. Hand bones as (along the forearm, towards the thumb, out of the palm).
_REST_RIGHT_BODY = {
    NOSE: (0.0, 1.0, 0.1),
    ARM_JOINTS["right"][0]: (-1.0, 0.0, 0.0),
    ARM_JOINTS["right"][1]: (-0.12, -1.0, 0.08),
    ARM_JOINTS["right"][2]: (-0.02, -1.0, 0.3),
}
_REST_HAND_LOCAL = {  # local hand point index -> direction of the bone ending there
    1: (0.35, 0.6, 0.25), 2: (0.6, 0.6, 0.3), 3: (0.75, 0.45, 0.35), 4: (0.8, 0.35, 0.4),
    5: (1.0, 0.3, 0.0), 9: (1.0, 0.05, 0.0), 13: (1.0, -0.15, 0.0), 17: (1.0, -0.35, 0.0),
}
for _finger_root in (5, 9, 13, 17):  # fingers gently curled, as a relaxed hand hangs
    _REST_HAND_LOCAL.update({_finger_root + 1: (1.0, 0.0, 0.2), _finger_root + 2: (1.0, 0.0, 0.45),
                             _finger_root + 3: (1.0, 0.0, 0.6)})

_MIRROR_BONE = np.array([_CHILD_BONE[int(MIRROR_INDEX[c])] for _, c in BONES])


def _rest_directions() -> np.ndarray:
    d = np.zeros((NUM_BONES, 3))
    for child, v in _REST_RIGHT_BODY.items():
        d[_CHILD_BONE[child]] = _unit(np.array(v))
    along = d[_CHILD_BONE[ARM_JOINTS["right"][2]]]
    radial = _unit(np.array([0.0, 0.0, 1.0]) - along[2] * along)
    palmar = np.cross(radial, along)  # right hand, as core.kinematics.palm_frame
    root = HAND_START["right"]
    for local, (a, r, p) in _REST_HAND_LOCAL.items():
        d[_CHILD_BONE[root + local]] = _unit(a * along + r * radial + p * palmar)
    left = [b for b, (_, c) in enumerate(BONES) if c == ARM_JOINTS["left"][0] or c in ARM_JOINTS["left"][1:]
            or HAND_START["left"] < c < HAND_START["left"] + HAND_SIZE]
    d[left] = d[_MIRROR_BONE[left]] * np.array([-1.0, 1.0, 1.0])
    return d


REST_DIRECTIONS: np.ndarray = _rest_directions()


def forward_kinematics(directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(..., 50, 3) joints from (..., B, 3) bone directions and (B,) lengths, the neck at the
    origin and hand roots on their arm's wrist. Every parent index is below its child except
    the nose (child of the neck)."""
    directions = np.asarray(directions, dtype=np.float64)
    joints = np.zeros(directions.shape[:-2] + (NUM_JOINTS, 3))
    for j in range(NUM_JOINTS):
        if j == NECK:
            continue
        parent = int(PARENTS[j])
        if j in _HAND_ROOTS:
            joints[..., j, :] = joints[..., parent, :]
        else:
            b = _CHILD_BONE[j]
            joints[..., j, :] = joints[..., parent, :] + lengths[b] * directions[..., b, :]
    return joints


def neutral_pose(lengths: np.ndarray) -> np.ndarray:
    """(50, 3) the rest pose with the given (B,) bone lengths."""
    return forward_kinematics(REST_DIRECTIONS[None], np.asarray(lengths, np.float64))[0]


def frame_speeds(joints: np.ndarray) -> np.ndarray:
    """(T-1,) the fastest joint's displacement between consecutive frames."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape[0] < 2:
        return np.zeros(0)
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=-1)


def _offsets(joints: np.ndarray) -> np.ndarray:
    """(..., 50, 3) every joint's offset from its parent (zero for the neck)."""
    parents = np.where(PARENTS < 0, NECK, PARENTS)
    return joints - joints[..., parents, :]


def _from_offsets(offsets: np.ndarray) -> np.ndarray:
    joints = np.zeros_like(offsets)
    for j in range(NUM_JOINTS):  # parents come first (the nose hangs off the neck)
        if j != NECK:
            joints[..., j, :] = joints[..., int(PARENTS[j]), :] + offsets[..., j, :]
    return joints


def _order_ok() -> bool:
    return all(int(PARENTS[j]) < j or j == NOSE for j in range(NUM_JOINTS) if j != NECK)


assert _order_ok()


def blend(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n, 50, 3) poses between a and b (both (50, 3)) at weights (n,) in [0, 1]: each joint's
    offset from its parent turns along the great circle and its length changes linearly, so
    bones never shrink through the middle as a straight blend of positions would make them."""
    oa, ob = _offsets(a[None])[0], _offsets(b[None])[0]
    la, lb = np.linalg.norm(oa, axis=-1), np.linalg.norm(ob, axis=-1)
    ua, ub = _unit(oa), _unit(ob)
    w = np.asarray(weights, dtype=np.float64)[:, None]
    dot = np.clip(np.sum(ua * ub, axis=-1), -1.0, 1.0)
    theta = np.arccos(dot)[None]
    sin = np.maximum(np.sin(theta), _EPS)
    small = theta < 1e-4
    wa = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / sin)
    wb = np.where(small, w, np.sin(w * theta) / sin)
    direction = _unit(wa[..., None] * ua + wb[..., None] * ub)
    length = (1.0 - w) * la + w * lb
    zero = (la < 1e-6) | (lb < 1e-6)  # zero-length links: a plain blend of the offsets
    offsets = direction * length[..., None]
    plain = (1.0 - w)[..., None] * oa + w[..., None] * ob
    offsets = np.where(zero[None, :, None], plain, offsets)
    return _from_offsets(offsets)


def smoothstep(n: int) -> np.ndarray:
    """(n,) eased weights strictly inside (0, 1): zero velocity at both ends."""
    x = (np.arange(n, dtype=np.float64) + 1.0) / (n + 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclasses.dataclass(frozen=True)
class RestEnds:
    lead: int   # frames before the take's first frame (rest hold + ease-in)
    tail: int   # frames after its last frame (ease-out + rest hold)
    max_speed: float  # the speed cap the transitions were made with (shoulder widths/frame)


def transition_frames(a: np.ndarray, b: np.ndarray, max_speed: float, *, min_frames: int = 6,
                      max_frames: int = 100) -> tuple[np.ndarray, int]:
    """The eased in-between frames from pose a to pose b (excluding both), as few as keep every
    joint at or under `max_speed` per frame (lengthened until the arcs obey it)."""
    n = max(min_frames, int(np.ceil(1.6 * float(np.linalg.norm(b - a, axis=-1).max())
                                    / max(max_speed, _EPS))))
    n = min(n, max_frames)
    for _ in range(6):
        between = blend(a, b, smoothstep(n))
        path = np.concatenate([a[None], between, b[None]])
        peak = float(frame_speeds(path).max())
        if peak <= max_speed or n >= max_frames:
            break
        n = min(max_frames, int(np.ceil(n * peak / max_speed)) + 1)
    return between, n


def ease_to_rest(joints: np.ndarray, *, rest: np.ndarray | None = None,
                 lengths: np.ndarray | None = None, hold: int = 4, percentile: float = 99.0,
                 min_speed: float = 0.01, margin: float = 0.95
                 ) -> tuple[np.ndarray, RestEnds]:
    """(T', 50, 3) the take with `hold` rest frames and an eased transition at both ends.

    rest: the (50, 3) neutral pose (default `neutral_pose(lengths)`, lengths default the take's
    median bone lengths with the shoulders spanning its median shoulder width, so the signer
    keeps its proportions and scale). The transitions' speed cap is
    `margin` x the take's own `percentile` speed (fastest joint per frame), at least
    `min_speed`, so the easing never jumps faster than the signing itself mostly moves.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3) or joints.shape[0] == 0:
        raise ValueError(f"expected joints of shape (T, 50, 3), got {joints.shape}")
    if rest is None:
        if lengths is None:
            child = np.array([c for _, c in BONES])
            parent = np.array([p for p, _ in BONES])
            lengths = np.median(np.linalg.norm(joints[:, child] - joints[:, parent], axis=-1), 0)
            # the rest shoulders span the take's median shoulder width (its canonical scale)
            width = float(np.median(np.linalg.norm(joints[:, L_SHOULDER] - joints[:, R_SHOULDER],
                                                   axis=-1)))
            span = [_CHILD_BONE[L_SHOULDER], _CHILD_BONE[R_SHOULDER]]
            lengths = np.array(lengths, dtype=np.float64)
            lengths[span] *= width / max(float(lengths[span].sum()), _EPS)
        rest = neutral_pose(lengths)
    rest = np.asarray(rest, dtype=np.float64) + joints[0, NECK]  # keep the take's neck
    speeds = frame_speeds(joints)
    cap = float(np.percentile(speeds, percentile)) if speeds.size else 0.0
    cap = max(margin * cap, min_speed)
    ease_in, n_in = transition_frames(rest, joints[0], cap)
    ease_out, n_out = transition_frames(joints[-1], rest, cap)
    held = np.repeat(rest[None], hold, axis=0)
    out = np.concatenate([held, ease_in, joints, ease_out, held])
    return out.astype(np.float32), RestEnds(hold + n_in, n_out + hold, cap)


__all__ = ["REST_DIRECTIONS", "forward_kinematics", "neutral_pose", "blend", "smoothstep",
           "transition_frames", "ease_to_rest", "RestEnds", "frame_speeds"]
