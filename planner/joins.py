"""Joining lexicon signs, fingerspelled letters and generated phrases into one signing.

Everything is done in joint space relative to parents: a pose is the unit direction of every
bone of `core.skeleton.BONES`; positions are rebuilt by forward kinematics from the neck with
one set of reference bone lengths, so every source ends up with the same signer proportions and
bone lengths stay exactly constant, inside clips and across joins.

* `fit_to_reference` turns any clip into directions and back with the reference lengths. For
  MediaPipe sources whose body depth is in another unit (meta["depth"] == "image-plane"), the
  head, shoulder and arm bones are *lifted*: their x-y projection is kept and the depth is
  whatever the reference length needs, towards the front (signing space is in front). Hands
  keep their recorded 3-D directions. Body parts a clip never shows (the passive arm below the
  frame) take a rest pose; short gaps are interpolated (a hand carried by its forearm).
* `transition` makes the in-between frames, each bone in its parent bone's frame: the joint's
  bend and azimuth follow a cubic Hermite whose end slopes are the clips' own velocities,
  clamped so a joint angle never leaves the range between its two ends; the palm turns as one
  rigid body; root bones slerp. `join_clips` picks the length so no joint moves faster than
  its speed cap. If a hand would pass through the torso, that arm swings forward about the
  shoulder (a half-sine bump over the in-between, `core.torso`) until it clears.
* `letter_segment` / `trim_to_hands` choose what of a recording to sign; `steady_arm` puts the
  letters of one fingerspelled word at one place.
The model's decoder does not expose an in-between (infilling) entry point, so all joins are
these blends; see docs/lexicon.md.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..core import kals, torso
from ..core.rest_pose import REST_DIRECTIONS, forward_kinematics, neutral_pose
from ..core.rotations import rotation_between
from ..core.sequence import KeypointSequence
from ..core.skeleton import (ARM_JOINTS, BONES, FPS, HAND_START, HAND_SIZE, MIRROR_INDEX, NECK,
                             NOSE, NUM_BONES, NUM_JOINTS, PARENTS, SIDES, mirror_confidence,
                             mirror_sagittal)

_EPS = 1e-9

# Reference signer, in shoulder widths. Body: median bone lengths of the PHOENIX14T train split
# in ../shared/data/phoenix14t_pt50 (the generator's training data), left/right averaged. Hands:
# the median MediaPipe hand of ../shared/data/fingerspelling (realistic proportions), scaled to
# the PHOENIX hand length (wrist -> middle tip 0.445). tests/test_lexicon_joins.py recomputes it.
_HAND_BONES_REF = (0.0963, 0.0912, 0.0721, 0.0588, 0.229, 0.1047, 0.0663, 0.0504, 0.2171,
                   0.1135, 0.0667, 0.0473, 0.2043, 0.1043, 0.0556, 0.0438, 0.1991, 0.0807,
                   0.0444, 0.038)
REFERENCE_BONE_LENGTHS: np.ndarray = np.array(
    (0.6244, 0.5036, 0.9397, 0.6389, 0.5036, 0.9397, 0.6389) + _HAND_BONES_REF + _HAND_BONES_REF,
    dtype=np.float64)
assert REFERENCE_BONE_LENGTHS.shape == (NUM_BONES,)

_CHILD_BONE = {c: b for b, (_, c) in enumerate(BONES)}
_PARENT_OF = np.array([p for p, _ in BONES])
_CHILD_OF = np.array([c for _, c in BONES])
_HAND_ROOTS = frozenset(HAND_START.values())


def _bones_where(test) -> np.ndarray:
    return np.array([b for b, (p, c) in enumerate(BONES) if test(p, c)], dtype=np.int64)


# Bone groups that are filled (rest pose / interpolation) together.
GROUPS: dict[str, np.ndarray] = {
    "head": _bones_where(lambda p, c: c == NOSE),
    "shoulders": _bones_where(lambda p, c: p == NECK and c != NOSE),
    "left_arm": _bones_where(lambda p, c: c in ARM_JOINTS["left"][1:]),
    "right_arm": _bones_where(lambda p, c: c in ARM_JOINTS["right"][1:]),
    "left_hand": _bones_where(lambda p, c: HAND_START["left"] < c < HAND_START["left"] + HAND_SIZE),
    "right_hand": _bones_where(lambda p, c: HAND_START["right"] < c < HAND_START["right"] + HAND_SIZE),
}
# Bones lifted from the image plane for sources whose body depth is unusable.
LIFTED_BONES = np.concatenate([GROUPS["head"], GROUPS["shoulders"], GROUPS["left_arm"],
                               GROUPS["right_arm"]])
FILLED_CONFIDENCE = 0.5  # rest-pose / interpolated joints: usable, but not observed


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


# ----- directions <-> positions ---------------------------------------------------------------
def bone_directions(joints: np.ndarray) -> np.ndarray:
    """(..., B, 3) unit direction of every bone (zero vector for a zero-length bone)."""
    joints = np.asarray(joints, dtype=np.float64)
    v = joints[..., _CHILD_OF, :] - joints[..., _PARENT_OF, :]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > _EPS, v / np.maximum(n, _EPS), 0.0)


def from_directions(directions: np.ndarray, lengths: np.ndarray = REFERENCE_BONE_LENGTHS) -> np.ndarray:
    """(T, 50, 3) joints by forward kinematics from the neck (core.rest_pose)."""
    return forward_kinematics(directions, lengths)


# ----- rest pose: one definition, in core.rest_pose (the generator's takes ease into it too) ----
def rest_pose(lengths: np.ndarray = REFERENCE_BONE_LENGTHS) -> np.ndarray:
    """(50, 3) the rest pose with the given bone lengths."""
    return neutral_pose(lengths)


# ----- fitting a clip to the reference signer -------------------------------------------------
def _lift(vectors: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Directions keeping each bone's x-y projection, with the depth its length needs."""
    planar = vectors[..., :2]
    n2 = np.linalg.norm(planar, axis=-1)
    depth2 = np.maximum(lengths ** 2 - n2 ** 2, 0.0)
    # The source depth sign is as unreliable as its size (a hand flips behind the chest);
    # signing happens in front of the body, so lifted bones point forward.
    sign = 1.0
    scale = np.where(n2 > lengths, lengths / np.maximum(n2, _EPS), 1.0)
    out = np.concatenate([planar * scale[..., None], (sign * np.sqrt(depth2))[..., None]], axis=-1)
    return _unit(out)


def _interpolate_missing(d: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill (T, 3) unit directions where `valid` is False: nlerp between neighbours, held at ends."""
    seen = np.flatnonzero(valid)
    frames = np.arange(d.shape[0])
    filled = np.stack([np.interp(frames, seen, d[seen, k]) for k in range(3)], axis=-1)
    return _unit(filled)


def _fill_hand_along_forearm(directions: np.ndarray, hand: np.ndarray, forearm: int,
                             valid: np.ndarray) -> None:
    """Fill a hand's missing frames in place: the nearest seen hand poses (before and after),
    carried by the forearm's rotation since then, blended by time. Keeps wrist angles."""
    seen = np.flatnonzero(valid)
    for t in np.flatnonzero(~valid):
        before, after = seen[seen < t], seen[seen > t]
        picks = [(int(before[-1]), 0.0)] if before.size else []
        if after.size:
            picks.append((int(after[0]), 0.0))
        if len(picks) == 2:
            t0, t1 = picks[0][0], picks[1][0]
            w1 = (t - t0) / (t1 - t0)
            picks = [(t0, 1.0 - w1), (t1, w1)]
        else:
            picks = [(picks[0][0], 1.0)]
        blend = np.zeros((hand.size, 3))
        for source, weight in picks:
            rot = rotation_between(directions[source, forearm], directions[t, forearm])
            blend += weight * (directions[source, hand] @ rot.T)
        directions[t, hand] = _unit(blend)


@dataclasses.dataclass
class FitReport:
    rest_groups: list[str]          # groups that took the rest pose (never seen enough)
    interpolated_frames: dict[str, int]


def fit_to_reference(seq: KeypointSequence, lengths: np.ndarray = REFERENCE_BONE_LENGTHS,
                     *, min_seen: float = 0.5, follow_forearm: bool = False
                     ) -> tuple[KeypointSequence, FitReport]:
    """The clip with every bone at the reference length and no missing joint.

    A group of bones (see GROUPS) seen in fewer than `min_seen` of the frames takes the rest
    pose (a hand follows its forearm); other gaps are interpolated. Filled joints get
    confidence FILLED_CONFIDENCE, observed ones 1.
    """
    joints = seq.joints.astype(np.float64)
    mask = seq.mask
    frames = seq.num_frames
    vectors = joints[:, _CHILD_OF] - joints[:, _PARENT_OF]
    valid = mask[:, _CHILD_OF] & mask[:, _PARENT_OF] & (np.linalg.norm(vectors, axis=-1) > 1e-6)
    directions = _unit(vectors)
    if seq.meta.get("depth") == "image-plane":
        source = directions.copy()
        directions[:, LIFTED_BONES] = _lift(vectors[:, LIFTED_BONES], lengths[LIFTED_BONES])
        for side in SIDES if follow_forearm else ():  # the hand turns with its lifted forearm
            forearm = _CHILD_BONE[ARM_JOINTS[side][2]]
            rot = rotation_between(source[:, forearm], directions[:, forearm])
            hand = GROUPS[f"{side}_hand"]
            directions[:, hand] = np.einsum("tij,tbj->tbi", rot, source[:, hand])
    rest = np.broadcast_to(REST_DIRECTIONS, (frames, NUM_BONES, 3)).copy()
    observed = np.ones((frames, NUM_JOINTS), dtype=bool)
    report = FitReport(rest_groups=[], interpolated_frames={})
    for name, bones in GROUPS.items():
        group_valid = valid[:, bones].all(axis=1)
        if group_valid.mean() < min_seen:
            directions[:, bones] = rest[:, bones]
            report.rest_groups.append(name)
            observed[:, _CHILD_OF[bones]] = False
            continue
        if not group_valid.all():
            report.interpolated_frames[name] = int((~group_valid).sum())
            observed[np.ix_(~group_valid, _CHILD_OF[bones])] = False
            if name.endswith("_hand"):
                continue  # after the arms: a missing hand follows its forearm
            for b in bones:
                directions[:, b] = _interpolate_missing(directions[:, b], group_valid)
    for side in SIDES:
        hand = GROUPS[f"{side}_hand"]
        if f"{side}_hand" in report.rest_groups or f"{side}_hand" not in report.interpolated_frames:
            continue
        _fill_hand_along_forearm(directions, hand, _CHILD_BONE[ARM_JOINTS[side][2]],
                                 valid[:, hand].all(axis=1))
    for side in SIDES:  # a rest hand hangs off the clip's own forearm, not the rest forearm
        if f"{side}_hand" in report.rest_groups and f"{side}_arm" not in report.rest_groups:
            forearm = _CHILD_BONE[ARM_JOINTS[side][2]]
            rot = rotation_between(REST_DIRECTIONS[forearm][None].repeat(frames, 0),
                                    directions[:, forearm])
            hand = GROUPS[f"{side}_hand"]
            directions[:, hand] = np.einsum("tij,tbj->tbi", rot, rest[:, hand])
    out = from_directions(directions, lengths)
    confidence = np.where(observed, 1.0, FILLED_CONFIDENCE).astype(np.float32)
    hand_roots = list(_HAND_ROOTS)
    confidence[:, hand_roots] = confidence[:, [ARM_JOINTS[s][2] for s in ("left", "right")]]
    meta = dict(seq.meta, fitted_to_reference=True, rest_groups=list(report.rest_groups))
    return seq.copy(joints=out.astype(np.float32), confidence=confidence, meta=meta), report


def mirror_clip(seq: KeypointSequence) -> KeypointSequence:
    """The same signing done with the other hand (sagittal mirror, left/right swapped)."""
    return seq.copy(joints=mirror_sagittal(seq.joints).astype(np.float32),
                    confidence=mirror_confidence(seq.confidence),
                    meta=dict(seq.meta, mirrored=not seq.meta.get("mirrored", False)))


# ----- transitions ---------------------------------------------------------------------------
def _slerp(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(n, B, 3) geodesic interpolation of unit (B, 3) vectors at parameters s (n,)."""
    dot = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)  # (B,)
    theta = np.arccos(dot)
    small = theta < 1e-4
    # nearly opposite bones: go round through a perpendicular (forward-ish) axis
    opposite = theta > np.pi - 1e-3
    if opposite.any():
        perp = _unit(np.cross(a[opposite], np.array([0.0, 0.0, 1.0])) + 1e-3)
        b = b.copy()
        b[opposite] = _unit(b[opposite] + 1e-2 * perp)
        dot = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
        theta = np.arccos(dot)
    sin = np.maximum(np.sin(theta), _EPS)
    s = s[:, None]
    wa = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / sin)
    wb = np.where(small, s, np.sin(s * theta) / sin)
    return _unit(wa[..., None] * a + wb[..., None] * b)


def _end_velocity(directions: np.ndarray, at_end: bool) -> np.ndarray:
    """(B, 3) per-frame direction velocity at the end (or start) of a clip's directions."""
    if directions.shape[0] < 2:
        return np.zeros(directions.shape[1:])
    v = directions[-1] - directions[-2] if at_end else directions[1] - directions[0]
    edge = directions[-1] if at_end else directions[0]
    return v - np.sum(v * edge, axis=-1, keepdims=True) * edge  # tangent to the sphere


# Parent bone of every bone (-1 for the bones hanging off the neck); a hand's bones hang off
# its forearm (the hand root is a zero-length link on the wrist).
_PARENT_BONE = np.array([_CHILD_BONE.get(int(PARENTS[p]) if p in _HAND_ROOTS else p, -1)
                         if p != NECK else -1 for p, _ in BONES])
_Z = np.array([0.0, 0.0, 1.0])


def _frame_of(parent_dirs: np.ndarray) -> np.ndarray:
    """(..., 3, 3) minimal rotation taking +Z to each parent direction (singular only for a
    parent pointing straight back, which signing arms and hands do not)."""
    rot = rotation_between(np.broadcast_to(_Z, parent_dirs.shape), parent_dirs)
    back = np.sum(parent_dirs * _Z, axis=-1) < -1.0 + 1e-9
    return np.where(back[..., None, None], np.diag([1.0, -1.0, -1.0]), rot)


def _bone_levels() -> list[np.ndarray]:
    depth = np.zeros(NUM_BONES, dtype=np.int64)
    for b, parent in enumerate(_PARENT_BONE):  # parents come first in BONES
        depth[b] = 0 if parent < 0 else depth[parent] + 1
    return [np.flatnonzero(depth == d) for d in range(1, int(depth.max()) + 1)]


_LEVELS = _bone_levels()  # bones with a parent, grouped by depth (each level after its parents)
_HAS_PARENT = np.flatnonzero(_PARENT_BONE >= 0)


def to_local(directions: np.ndarray) -> np.ndarray:
    """(..., B, 3) each bone's direction in its parent bone's frame (world for neck bones)."""
    local = directions.copy()
    frames = _frame_of(directions[..., _PARENT_BONE[_HAS_PARENT], :])
    local[..., _HAS_PARENT, :] = np.einsum("...ji,...j->...i", frames, directions[..., _HAS_PARENT, :])
    return local


def from_local(local: np.ndarray) -> np.ndarray:
    """Inverse of `to_local`, one tree level at a time."""
    directions = local.copy()
    for level in _LEVELS:
        frames = _frame_of(directions[..., _PARENT_BONE[level], :])
        directions[..., level, :] = np.einsum("...ij,...j->...i", frames, local[..., level, :])
    return directions


def transition(before: np.ndarray, after: np.ndarray, frames: int,
               lengths: np.ndarray = REFERENCE_BONE_LENGTHS, *, avoid_torso: bool = True
               ) -> np.ndarray:
    """(frames, B, 3) bone directions strictly between the last pose of `before` and the first
    of `after` (both (T, B, 3) direction arrays).

    Interpolated per bone in its parent's frame, so a joint's angle moves from one end's value
    to the other's instead of wandering (a hand turns with its forearm)."""
    if frames <= 0:
        return np.zeros((0, NUM_BONES, 3))
    before = np.concatenate([before[:1], before])[-2:]  # a one-frame clip (the rest pose)
    after = np.concatenate([after, after[-1:]])[:2]
    edge_before, edge_after = to_local(before), to_local(after)
    a, b = edge_before[-1], edge_after[0]
    n = frames + 1
    t = np.arange(1, n) / n
    h10, h01, h11 = t ** 3 - 2 * t ** 2 + t, -2 * t ** 3 + 3 * t ** 2, t ** 3 - t ** 2
    base = _slerp(a, b, h01)  # smooth (zero-slope) profile along the geodesic
    # add the clips' own end velocities (per frame -> per unit t: times n), bounded by the chord
    chord = np.linalg.norm(b - a, axis=-1, keepdims=True)
    va = _end_velocity(edge_before, True) * n
    vb = _end_velocity(edge_after, False) * n
    va *= np.minimum(1.0, chord / np.maximum(np.linalg.norm(va, axis=-1, keepdims=True), _EPS))
    vb *= np.minimum(1.0, chord / np.maximum(np.linalg.norm(vb, axis=-1, keepdims=True), _EPS))
    local = _unit(base + h10[:, None, None] * va + h11[:, None, None] * vb)
    child = _PARENT_BONE >= 0  # joint angles: interpolated as angles, never past both ends
    local[:, child] = _spherical_hermite(edge_before[:, child], edge_after[:, child], t)
    for side in SIDES:  # the palm turns as one rigid body, not bone by bone
        local[:, _PALM_BONES[side]] = _rigid_palm(a, b, h01, side, lengths)
    if avoid_torso:
        return _keep_hands_out_of_torso(local, before[-1], after[0], lengths)
    return from_local(local)


def _spherical(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Polar angle from +Z (the joint's bend) and azimuth of unit vectors."""
    return np.arccos(np.clip(v[..., 2], -1.0, 1.0)), np.arctan2(v[..., 1], v[..., 0])


def _hermite_scalar(x0: np.ndarray, x1: np.ndarray, m0: np.ndarray, m1: np.ndarray,
                    t: np.ndarray) -> np.ndarray:
    """(n, ...) cubic Hermite between x0 and x1 with slopes m0, m1 (per unit t), kept inside
    [min(x0, x1), max(x0, x1)] so it never overshoots either end."""
    chord = np.abs(x1 - x0)
    m0 = np.clip(m0, -chord, chord)
    m1 = np.clip(m1, -chord, chord)
    t = t.reshape((-1,) + (1,) * x0.ndim)
    value = ((2 * t ** 3 - 3 * t ** 2 + 1) * x0 + (t ** 3 - 2 * t ** 2 + t) * m0
             + (-2 * t ** 3 + 3 * t ** 2) * x1 + (t ** 3 - t ** 2) * m1)
    return np.clip(value, np.minimum(x0, x1), np.maximum(x0, x1))


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _spherical_hermite(edge_before: np.ndarray, edge_after: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(n, B', 3) local directions between the last of `edge_before` and the first of
    `edge_after` ((2, B', 3) each), bend and azimuth interpolated separately: the bend (the
    joint angle KALS measures) goes monotonically from one end's value to the other's."""
    n = t.size + 1
    theta_b, phi_b = _spherical(edge_before)
    theta_a, phi_a = _spherical(edge_after)
    theta0, theta1 = theta_b[-1], theta_a[0]
    phi0 = phi_b[-1]
    phi1 = phi0 + _wrap(phi_a[0] - phi0)
    m_theta0, m_theta1 = (theta_b[-1] - theta_b[-2]) * n, (theta_a[1] - theta_a[0]) * n
    m_phi0, m_phi1 = _wrap(phi_b[-1] - phi_b[-2]) * n, _wrap(phi_a[1] - phi_a[0]) * n
    theta = _hermite_scalar(theta0, theta1, m_theta0, m_theta1, t)
    phi = _hermite_scalar(phi0, phi1, m_phi0, m_phi1, t)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


_PALM_BONES = {s: np.array([_CHILD_BONE[HAND_START[s] + k] for k in (1, 5, 9, 13, 17)]) for s in SIDES}


def _palm_frame(local: np.ndarray, side: str, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) orthonormal palm frame (columns) from the local palm bones and their directions
    in it (5, 3)."""
    bones = _PALM_BONES[side]
    points = local[bones] * lengths[bones][:, None]  # thumb cmc, index/middle/ring/pinky mcp
    along = _unit(points[2])
    across = points[1] - points[4]
    radial = _unit(across - np.dot(across, along) * along)
    frame = np.stack([along, radial, np.cross(along, radial)], axis=1)
    return frame, local[bones] @ frame


def _rotation_log(rot: np.ndarray) -> np.ndarray:
    """Axis * angle of a 3x3 rotation."""
    angle = float(np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)))
    if angle < 1e-8:
        return np.zeros(3)
    if angle > np.pi - 1e-4:  # half turn: the axis is the eigenvector of eigenvalue 1
        values, vectors = np.linalg.eigh(0.5 * (rot + rot.T))
        return np.real(vectors[:, int(np.argmax(values))]) * angle
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    return axis / (2.0 * np.sin(angle)) * angle


def _rotation_exp(vector: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(vector))
    if angle < 1e-12:
        return np.eye(3)
    k = vector / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def _rigid_palm(a: np.ndarray, b: np.ndarray, profile: np.ndarray, side: str,
                lengths: np.ndarray) -> np.ndarray:
    """(n, 5, 3) local palm-bone directions: the palm frame slerped from a to b, the palm's
    own shape blended inside it."""
    frame_a, shape_a = _palm_frame(a, side, lengths)
    frame_b, shape_b = _palm_frame(b, side, lengths)
    turn = _rotation_log(frame_a.T @ frame_b)
    out = np.empty((profile.size, 5, 3))
    for k, h in enumerate(profile):
        frame = frame_a @ _rotation_exp(h * turn)
        out[k] = _unit((1.0 - h) * shape_a + h * shape_b) @ frame.T
    return out


def _keep_hands_out_of_torso(local: np.ndarray, a: np.ndarray, b: np.ndarray,
                             lengths: np.ndarray) -> np.ndarray:
    """World directions of `local`; where a hand joint that neither end pose has inside the
    torso box would pass through it, that arm swings forward by the weakest bump that is zero
    at both ends and clears it (`core.torso.clear_with_bump`: the one definition of hands out
    of the torso, which the generator's clean-up uses too). Judged per joint: one finger
    inside at an end pose does not excuse the whole hand passing through."""
    out = from_local(local)
    joints = from_directions(out, lengths)
    end_depth = kals.torso_depth(from_directions(np.stack([a, b]), lengths))
    margin = torso.default_margin()
    cleared = joints
    for side in SIDES:
        excused = (end_depth[:, torso.hand_joints(side)] > margin).any(axis=0)
        cleared = torso.clear_with_bump(cleared, side, margin, excused)
    if cleared is joints:
        return out
    swung = bone_directions(cleared)  # a rigid swing: lengths kept, zero-length links as they were
    return np.where(lengths[None, :, None] > _EPS, swung, out)


def transition_length(before_pose: np.ndarray, after_pose: np.ndarray, *, max_speed: float,
                      min_frames: int = 2, max_frames: int = 40) -> int:
    """Frames needed so no joint exceeds `max_speed` (shoulder widths/frame): the Hermite
    profile peaks at 1.5x the mean speed."""
    distance = float(np.linalg.norm(after_pose - before_pose, axis=-1).max())
    return int(np.clip(np.ceil(1.5 * distance / max(max_speed, _EPS)) - 1, min_frames, max_frames))


MAX_TRANSITION_FRAMES = 60  # 2.4 s: longer in-betweens would read as a pause


@dataclasses.dataclass
class Joined:
    sequence: KeypointSequence
    items: list[tuple[int, int]]        # [start, stop) frame range of every clip in the output
    transitions: list[tuple[int, int]]  # [start, stop) frames of every in-between, in order
    speeds: list[float]                 # the speed cap each in-between was made with


def join_clips(clips: list[KeypointSequence], *, lengths: np.ndarray = REFERENCE_BONE_LENGTHS,
               max_speed: float = 0.12, min_frames: int = 2, lead_in: bool = False,
               join_speeds: Sequence[float | None] | None = None) -> Joined:
    """Concatenate clips already fitted to `lengths` with generated in-betweens.

    `lead_in` adds transitions from and to the rest pose at the start and end. No joint of an
    in-between moves faster than `max_speed` (shoulder widths per frame), or than
    `join_speeds[k]` for the join before clip k+1 where that is given (letters of one word).
    """
    if not clips:
        raise ValueError("join_clips needs at least one clip")
    speeds = list(join_speeds) if join_speeds is not None else [None] * (len(clips) - 1)
    if len(speeds) != len(clips) - 1:
        raise ValueError(f"join_speeds needs {len(clips) - 1} values, got {len(speeds)}")
    dirs = [bone_directions(c.joints) for c in clips]
    confs = [c.confidence for c in clips]
    rest = REST_DIRECTIONS[None]
    pieces: list[np.ndarray] = []
    conf_pieces: list[np.ndarray] = []
    items: list[tuple[int, int]] = []
    transitions: list[tuple[int, int]] = []
    caps: list[float] = []
    cursor = 0

    def add_transition(before: np.ndarray, after: np.ndarray, cap: float | None = None) -> None:
        nonlocal cursor
        cap = max_speed if cap is None else cap
        n = transition_length(from_directions(before[-1:], lengths)[0],
                              from_directions(after[:1], lengths)[0],
                              max_speed=cap, min_frames=min_frames)
        between = transition(before, after, n, lengths)
        for _ in range(4):  # arcs are longer than chords: lengthen until the cap holds
            path = from_directions(np.concatenate([before[-1:], between, after[:1]]), lengths)
            peak = float(np.linalg.norm(np.diff(path, axis=0), axis=-1).max())
            if peak <= cap * 1.02 or n >= MAX_TRANSITION_FRAMES:
                break
            n = min(MAX_TRANSITION_FRAMES, int(np.ceil(n * peak / cap)) + 1)
            between = transition(before, after, n, lengths)
        pieces.append(between)
        conf_pieces.append(np.ones((n, NUM_JOINTS), dtype=np.float32))
        transitions.append((cursor, cursor + n))
        caps.append(cap)
        cursor += n

    if lead_in:
        add_transition(rest, dirs[0])
    for k, (d, c) in enumerate(zip(dirs, confs)):
        if k > 0:
            add_transition(dirs[k - 1], d, speeds[k - 1])
        pieces.append(d)
        conf_pieces.append(c)
        items.append((cursor, cursor + d.shape[0]))
        cursor += d.shape[0]
    if lead_in:
        add_transition(dirs[-1], rest)
    joints = from_directions(np.concatenate(pieces), lengths)
    seq = KeypointSequence(joints=joints.astype(np.float32),
                           confidence=np.concatenate(conf_pieces).astype(np.float32), fps=FPS)
    return Joined(seq, items, transitions, caps)


# ----- choosing what of a recording to use -----------------------------------------------------
MOVING_LETTER_SPEED = 0.12  # shoulder widths/frame (hand points): calmest-window speed of a moving letter
# (measured: J, Z, ß in gsg/ase/sgg 0.14-0.74; static letters mostly below 0.07, jitter up to 0.15)


def active_side(seq: KeypointSequence) -> str:
    """The hand a (one-handed) recording signs with: the one detected in more frames, raised
    higher on ties."""
    mask = seq.mask
    counts = {s: int(mask[:, HAND_START[s]].sum()) for s in SIDES}
    if counts["left"] == counts["right"]:
        height = {s: float(np.mean(seq.joints[:, ARM_JOINTS[s][2], 1])) for s in SIDES}
        return max(SIDES, key=lambda s: (height[s], s == "right"))
    return max(SIDES, key=lambda s: counts[s])


def _longest_run(flags: np.ndarray) -> tuple[int, int]:
    best, start = (0, 0), None
    for k, flag in enumerate(list(flags) + [False]):
        if flag and start is None:
            start = k
        elif not flag and start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    return best


def letter_segment(seq: KeypointSequence, hold_frames: int, side: str | None = None
                   ) -> tuple[int, int, bool]:
    """[start, stop) of the part of a letter recording to sign, and whether the letter moves.

    The recording raises the hand, shows the letter and lowers it. The shown part is the
    longest run of frames with the hand detected and the wrist in the top 70 % of its height
    range; a static letter uses the calmest `hold_frames` window of it, a letter whose calmest
    window still moves faster than MOVING_LETTER_SPEED (J, Z, umlaut shakes) all of it.
    """
    side = side or active_side(seq)
    root = HAND_START[side]
    detected = seq.mask[:, root]
    if not detected.any():
        raise ValueError(f"{seq.meta.get('source', '<clip>')}: the {side} hand is never detected")
    wrist_y = seq.joints[:, ARM_JOINTS[side][2], 1].astype(np.float64)
    top, bottom = wrist_y[detected].max(), wrist_y[detected].min()
    raised = detected.copy()
    if top - bottom > 0.3:
        raised &= wrist_y >= top - 0.3 * (top - bottom)
    start, stop = _longest_run(raised)
    hand = seq.joints[start:stop, root:root + HAND_SIZE].astype(np.float64)
    step = np.linalg.norm(np.diff(hand, axis=0), axis=-1).mean(axis=-1)  # (n-1,)
    width = min(hold_frames, stop - start)
    if width < 2 or step.size < width - 1:
        return start, stop, False
    window = np.convolve(step, np.ones(width - 1), mode="valid") / (width - 1)
    best = int(np.argmin(window))
    if window[best] > MOVING_LETTER_SPEED:
        return start, stop, True
    return start + best, start + best + width, False


def trim_to_hands(seq: KeypointSequence) -> tuple[int, int]:
    """[start, stop) without the leading/trailing frames where no hand is detected (the hands
    rising from and falling to the lap)."""
    either = seq.mask[:, HAND_START["left"]] | seq.mask[:, HAND_START["right"]]
    if not either.any():
        return 0, seq.num_frames
    seen = np.flatnonzero(either)
    return int(seen[0]), int(seen[-1]) + 1


# ----- fingerspelling in one place -------------------------------------------------------------
def _two_bone_ik(shoulder: np.ndarray, elbow: np.ndarray, target: np.ndarray, upper: float,
                 fore: float) -> tuple[np.ndarray, np.ndarray]:
    """Upper-arm and forearm directions putting the wrist at `target` (as near as the arm
    reaches), the elbow kept on the side it was (its bend plane)."""
    reach = target - shoulder
    distance = float(np.clip(np.linalg.norm(reach), abs(upper - fore) + 1e-6, upper + fore - 1e-6))
    axis = _unit(reach)
    along = (upper ** 2 - fore ** 2 + distance ** 2) / (2.0 * distance)
    height = np.sqrt(max(upper ** 2 - along ** 2, 0.0))
    pole = elbow - shoulder
    pole = pole - np.dot(pole, axis) * axis
    if np.linalg.norm(pole) < 1e-6:  # a straight arm: bend down
        pole = np.array([0.0, -1.0, 0.0]) - axis[1] * axis
    new_elbow = shoulder + along * axis + height * _unit(pole)
    new_wrist = shoulder + distance * axis
    return _unit(new_elbow - shoulder), _unit(new_wrist - new_elbow)


def steady_arm(clips: Sequence[KeypointSequence], side: str,
               lengths: np.ndarray = REFERENCE_BONE_LENGTHS) -> list[KeypointSequence]:
    """Static letters of one fingerspelled word signed at one place: each clip's `side` arm is
    moved (two-bone IK, elbow in its own bend plane) so its wrist sits at the word's median
    wrist position; the hand keeps its recorded orientation and shape. Clips are fitted ones."""
    shoulder_j, elbow_j, wrist_j = ARM_JOINTS[side]
    wrists = np.concatenate([c.joints[:, wrist_j] for c in clips]).astype(np.float64)
    target = np.median(wrists, axis=0)
    upper_b, fore_b = _CHILD_BONE[elbow_j], _CHILD_BONE[wrist_j]
    out = []
    for clip in clips:
        d = bone_directions(clip.joints)
        offset = target - np.median(clip.joints[:, wrist_j].astype(np.float64), axis=0)
        for t in range(clip.num_frames):
            joints = clip.joints[t].astype(np.float64)
            d[t, upper_b], d[t, fore_b] = _two_bone_ik(
                joints[shoulder_j], joints[elbow_j], joints[wrist_j] + offset,
                lengths[upper_b], lengths[fore_b])
        out.append(clip.copy(joints=from_directions(d, lengths).astype(np.float32),
                             meta=dict(clip.meta, steady_arm=side)))
    return out
