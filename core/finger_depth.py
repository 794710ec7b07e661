"""Monocular hand keypoints: finger segments whose depth came out the wrong way round.

A hand detector working from one camera (MediaPipe Hands in a recording) places each finger
joint well in the image and poorly in depth. Given a segment's image-plane vector and its
length, two depths fit: towards or away from the camera. Where the detector takes the wrong
one, a PIP or DIP joint bends backwards, away from the palm, which a hand does by a few
degrees at most. On the shared MediaPipe samples 5 % of PIP / DIP joint-frames bend
backwards by more than 30 degrees (scripts/measure_finger_bends.py).

`plausible_finger_depth` takes the other depth for such a segment: the segment after the
joint is mirrored in depth (its image-plane part kept, its depth relative to the joint
negated, so its length and its picture stay the same), the rest of the finger carried with
it, where that bends the joint no more than BACKWARDS_DEG backwards. A segment lying in the
image plane has no other depth and stays as it is. Thumbs are left alone: their joints turn
about axes of their own that the palm frame does not give.

Pure numpy; the MediaPipe readers (core.io.posefile) call it before normalising, in the
camera's axes (depth = canonical Z).
"""
from __future__ import annotations

import numpy as np

from .kinematics import palm_frame
from .skeleton import FINGER_CHAINS, HAND_START, SIDES

# A PIP / DIP joint bent backwards by more than this is taken to be a depth error (real
# hands hyperextend them by ~0-10 deg actively, ~30 deg pushed).
BACKWARDS_DEG = 30.0
LONG_FINGERS = ("index", "middle", "ring", "pinky")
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
    return np.where(np.sum(np.cross(u, v) * hinge, -1) >= 0, angle, -angle)


def plausible_finger_depth(joints: np.ndarray, mask: np.ndarray, *,
                           depth_axis: np.ndarray | tuple = (0.0, 0.0, 1.0),
                           backwards_deg: float = BACKWARDS_DEG) -> tuple[np.ndarray, int]:
    """(T, 50, 3) joints with the depth of finger segments after a PIP / DIP joint bent more
    than `backwards_deg` backwards mirrored where that makes the bend plausible, and how
    many segments were mirrored. Only frames where the finger and the palm are all seen
    (`mask` (T, 50)) are looked at; nothing else changes."""
    out = np.array(joints, dtype=np.float64, copy=True)
    mask = np.asarray(mask, dtype=bool)
    d = np.asarray(depth_axis, dtype=np.float64)
    d = d / np.linalg.norm(d)
    mirrored = 0
    with np.errstate(invalid="ignore"):   # unseen points may be anything: never changed
        for side in SIDES:
            mirrored += _mirror_hand(out, mask, side, d, backwards_deg)
    return out, mirrored


def _mirror_hand(out: np.ndarray, mask: np.ndarray, side: str, d: np.ndarray,
                 backwards_deg: float) -> int:
    """Mirror one hand's segments of `out` in place (`plausible_finger_depth`); how many."""
    mirrored = 0
    root = HAND_START[side]
    palm_seen = mask[:, [root + k for k in _PALM_POINTS]].all(axis=1)
    if not palm_seen.any():
        return 0
    hinge = _hinge(out, side)     # from wrist and MCPs: no mirroring below moves them
    for finger in LONG_FINGERS:
        chain = [root + k for k in FINGER_CHAINS[finger]]
        seen = palm_seen & mask[:, chain].all(axis=1)
        for i in (1, 2):          # PIP, then DIP (after the PIP's segment is settled)
            a, b, c = chain[i - 1], chain[i], chain[i + 1]
            u, v = out[:, b] - out[:, a], out[:, c] - out[:, b]
            other = v - 2.0 * (v @ d)[:, None] * d
            fix = (seen & (_bend(u, v, hinge) < -backwards_deg)
                   & (_bend(u, other, hinge) >= -backwards_deg))
            if fix.any():
                out[np.ix_(fix, chain[i + 1:])] += (other - v)[fix, None]
                mirrored += int(fix.sum())
    return mirrored
