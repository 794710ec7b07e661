"""Monocular hand keypoints: finger segments whose depth came out the wrong way round.

A hand detector working from one camera (MediaPipe Hands in a recording) places each finger
joint well in the image and poorly in depth. Given a segment's image-plane vector and its
length, two depths fit: towards or away from the camera. Where the detector takes the wrong
one, a PIP or DIP joint bends backwards, away from the palm, which a hand does by a few
degrees at most. On the shared MediaPipe samples 5 % of PIP / DIP joint-frames bend
backwards by more than 30 degrees (scripts/measure_finger_bends.py).

`plausible_finger_depth` chooses, for the segment after each PIP and DIP, between the
detector's depth and its mirror image (the image-plane part kept, the depth relative to the
joint negated, so the segment's length and its picture stay the same; the rest of the finger
carried with it): along each run of frames where the finger is seen, the choice that bends the
joint least out of its range (beyond BACKWARDS_DEG backwards, or past FLEXION_MAX) while the
segment turns least between frames (a two-state Viterbi path), so a finger does not pop
between a mirrored frame and its neighbour.
A segment lying in the image plane has no other depth and stays as it is. Thumbs are left
alone: measured, the same rule about their own hinge takes them further from the truth.

Pure numpy; the MediaPipe readers (core.io.posefile) call it before normalising, in the
camera's axes (depth = canonical Z).
"""
from __future__ import annotations

import numpy as np

from .kinematics import ANATOMICAL_LIMITS, ANGLE_NAMES, palm_frame
from .rotations import cross, unit
from .skeleton import FINGER_CHAINS, HAND_START, SIDES

# A PIP / DIP joint bent backwards by more than this is taken to be a depth error (real
# hands hyperextend them by ~0-10 deg actively, ~30 deg pushed).
BACKWARDS_DEG = 30.0
# What a degree of a segment's turn between two frames costs, in degrees out of the joint's
# range: a depth that flips for one frame and back is a pop on the rig. Measured (docs/io.md):
# frame by frame (0) the real DGS / ASL clips get 2.9x / 1.4x the finger-segment turns > 90 deg
# between frames of the detector's points; 1.0 keeps them as the detector's (363 vs 359).
TURN_WEIGHT = 1.0
MIRROR_COST = 0.3        # degrees: with no evidence either way, the detector's depth stays
LONG_FINGERS = ("index", "middle", "ring", "pinky")
# A PIP / DIP flexed past this is taken to be a depth error too: the KALS anatomical maxima
# (100 and 90 deg) plus 15 deg, as a fist's pinky flexes a little past the average limit
# (a mirrored segment can fold a finger to 140 deg).
FLEXION_SLACK = 15.0
FLEXION_MAX = tuple(dict(zip(ANGLE_NAMES, ANATOMICAL_LIMITS))[f"right_index_{joint}"].high
                    + FLEXION_SLACK for joint in ("pip", "dip"))
_PALM_POINTS = (0, 5, 9, 17)      # wrist and the MCPs palm_frame reads


def signed_bends(joints: np.ndarray, side: str) -> np.ndarray:
    """(T, 8) PIP and DIP bends (degrees) of index..pinky of one hand, positive curling
    towards the palm (about palm_frame's radial axis, mirrored for the left hand)."""
    joints = np.asarray(joints, dtype=np.float64)
    hinge = _hinge(joints, side)
    root = HAND_START[side]
    out = []
    for finger in LONG_FINGERS:
        chain = [root + k for k in FINGER_CHAINS[finger]]          # MCP, PIP, DIP, tip
        for a, b, c in zip(chain, chain[1:], chain[2:]):
            out.append(_bend(joints[:, b] - joints[:, a], joints[:, c] - joints[:, b], hinge))
    return np.stack(out, axis=-1)


def _hinge(joints: np.ndarray, side: str) -> np.ndarray:
    # right hand: palmar = radial x along, so a finger curling to the palm turns about
    # +radial; the left hand is the mirror image
    _, radial, _ = palm_frame(joints, side)
    return radial if side == "right" else -radial


def _bend(u: np.ndarray, v: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    cos = np.sum(u * v, -1) / np.maximum(np.linalg.norm(u, axis=-1)
                                         * np.linalg.norm(v, axis=-1), 1e-12)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.where(np.sum(cross(u, v) * hinge, -1) >= 0, angle, -angle)


def plausible_finger_depth(joints: np.ndarray, mask: np.ndarray, *,
                           depth_axis: np.ndarray | tuple = (0.0, 0.0, 1.0),
                           backwards_deg: float = BACKWARDS_DEG,
                           turn_weight: float = TURN_WEIGHT) -> tuple[np.ndarray, int]:
    """(T, 50, 3) joints with the depth of the PIP -> DIP and DIP -> tip segments of
    index..pinky chosen (the detector's, or its mirror image in depth) along each run of
    frames where the finger and the palm are all seen (`mask` (T, 50)), and how many
    segment-frames were mirrored. The choice minimises, per segment over its run, the bend
    beyond `backwards_deg` backwards or past FLEXION_MAX plus `turn_weight` x the segment's
    turn between frames (degrees), a mirrored frame costing MIRROR_COST more (no evidence
    either way keeps the detector's depth); turn_weight 0 chooses frame by frame. Nothing
    else changes."""
    out = np.array(joints, dtype=np.float64, copy=True)
    mask = np.asarray(mask, dtype=bool)
    d = np.asarray(depth_axis, dtype=np.float64)
    d = d / np.linalg.norm(d)
    mirrored = 0
    with np.errstate(invalid="ignore"):   # unseen points may be anything: never changed
        for side in SIDES:
            mirrored += _choose_hand(out, mask, side, d, backwards_deg, turn_weight)
    return out, mirrored


def _choose_hand(out: np.ndarray, mask: np.ndarray, side: str, d: np.ndarray,
                 backwards_deg: float, turn_weight: float) -> int:
    """Choose one hand's segment depths in `out`, in place; how many segment-frames were
    mirrored. The four fingers at once: PIP segments, then DIP segments (after the PIP's)."""
    root = HAND_START[side]
    palm_seen = mask[:, [root + k for k in _PALM_POINTS]].all(axis=1)
    if not palm_seen.any():
        return 0
    hinge = _hinge(out, side)[:, None]     # from wrist and MCPs: no mirroring moves them
    chains = np.array([[root + k for k in FINGER_CHAINS[f]] for f in LONG_FINGERS])  # (4, 4)
    seen = palm_seen[:, None] & mask[:, chains].all(axis=2)                           # (T, 4)
    mirrored = 0
    for i in (1, 2):
        a, b, c = chains[:, i - 1], chains[:, i], chains[:, i + 1]
        u, v = out[:, b] - out[:, a], out[:, c] - out[:, b]                  # (T, 4, 3)
        other = v - 2.0 * (v @ d)[..., None] * d
        # degrees past the joint's range: backwards beyond the limit, or flexed past
        # FLEXION_MAX (a mirror can fold a finger further than any hand does)
        cost = np.stack([np.maximum(-bend - backwards_deg, 0.0)
                         + np.maximum(bend - FLEXION_MAX[i - 1], 0.0)
                         for bend in (_bend(u, x, hinge) for x in (v, other))], axis=-1)
        cost[..., 1] += MIRROR_COST
        cost = np.where(seen[..., None], cost, 0.0)
        units = np.stack([unit(v), unit(other)], axis=2)                     # (T, 4, 2, 3)
        choice = _cheapest_path(cost, units, seen, turn_weight)              # (T, 4)
        for f in range(len(LONG_FINGERS)):
            rows = choice[:, f]
            if rows.any():
                out[np.ix_(rows, chains[f, i + 1:])] += (other - v)[rows, f, None]
                mirrored += int(rows.sum())
    return mirrored


def _cheapest_path(cost: np.ndarray, units: np.ndarray, seen: np.ndarray,
                   turn_weight: float) -> np.ndarray:
    """Viterbi over two states (0 keep, 1 mirror) per segment: (T, F, 2) state costs,
    (T, F, 2, 3) the segment's direction in each state, (T, F) where it is seen -> (T, F)
    True where the cheapest path of its run mirrors. A frame not seen ends a run."""
    frames, fingers = seen.shape
    total = np.zeros((frames, fingers, 2))
    back = np.zeros((frames, fingers, 2), dtype=np.intp)
    linked = np.zeros((frames, fingers), dtype=bool)        # frame t continues t-1's run
    linked[1:] = seen[1:] & seen[:-1]
    # the turn's cost from state p at t-1 to state k at t, every frame at once: (T-1, F, k, p)
    cos = np.einsum("tfkx,tfpx->tfkp", units[1:], units[:-1])
    turn = turn_weight * np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    total[0] = cost[0]
    rows = np.arange(fingers)
    for t in range(1, frames):
        step = total[t - 1][:, None, :] + turn[t - 1]
        back[t] = step[..., 1] < step[..., 0]          # the cheaper previous state (ties: keep)
        best = np.minimum(step[..., 0], step[..., 1])
        total[t] = np.where(linked[t][:, None], best, 0.0) + cost[t]
    cheaper = (total[..., 1] < total[..., 0]).astype(np.intp)   # (T, F): each frame's own best
    choice = np.zeros((frames, fingers), dtype=np.intp)
    state = cheaper[-1]
    for t in range(frames - 1, -1, -1):
        if t + 1 < frames:   # where frame t ends a run, its own cheapest state starts again
            state = np.where(linked[t + 1], state, cheaper[t])
        choice[t] = state
        state = back[t][rows, state]
    return (choice == 1) & seen
