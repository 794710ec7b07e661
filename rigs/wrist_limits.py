"""The wrist limit of place / reach mode (pure numpy).

Those modes put the wrist where the signer's is (in the rig's sign space) and take the hand's
orientation from the data, but the forearm that reaches the wrist has the RIG's proportions,
so it can meet the data's palm at an angle no wrist makes: measured before this module, on the
MPFB rig over PHOENIX dev, DGS and 100 ASL signs, 222 frames whose rig-layer wrist angle was
past the KALS limit where the signer's was within it, by up to 99 deg. The wrist angle
(`core.kinematics.wrist_angles`) depends only on the forearm DIRECTION in the palm's frame, so
with the wrist and the palm fixed the one free choice is where the elbow sits on its circle
about the shoulder -> wrist axis. Least visible first:

1. `swivel_elbow`: turn the elbow from the signer's pole (what the IK uses) towards the pole
   at which the forearm runs as the signer's does (there the wrist bends as the signer's), only
   as far as needed, smoothed over neighbouring frames;
2. `clamp_hand`: where no swivel is enough, turn the hand by the smallest rotation that brings
   the angle onto the limit (the palm then differs from the data in those frames only).

The limits (`allowed`): core.kals' calibrated wrist limits where the signer's own angle
respects them; where the signer's angle is past a limit, the rig may bend up to
SOURCE_SLACK_DEG further than the signer (the source layer flags those frames already). Frames where the source's wrist angle is not
measured (hand untracked) are left alone.
"""
from __future__ import annotations

import numpy as np

from ..core.cleaning import smooth3
from ..core.kals import calibrated_limits
from ..core.kinematics import ANGLE_NAMES, wrist_angles
from ..core.rotations import axis_angle_matrix, cross, rotation_between, unit

SOURCE_SLACK_DEG = 15.0  # where the signer is past a limit, the rig may bend this much further
TOLERANCE_DEG = 0.5      # excess below this is no violation (rounding, the smoothing)
_STEPS = 12              # swivel samples between the signer's pole and the forearm's


def default_limits(side: str) -> np.ndarray:
    """(2, 2) [[flexion lo, hi], [deviation lo, hi]] degrees: core.kals' calibrated limits."""
    lim = calibrated_limits()
    rows = [ANGLE_NAMES.index(f"{side}_wrist_flexion"), ANGLE_NAMES.index(f"{side}_wrist_deviation")]
    return np.asarray(lim[rows], dtype=np.float64)


def allowed(source_angles: np.ndarray, measured: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """(T, 2, 2) per-frame [lo, hi] of flexion and deviation: the `limits` the source
    respects. Where the source's own angle ((T, 2) degrees) is past a limit, that side is
    moved to the source's angle plus SOURCE_SLACK_DEG (the source layer flags that frame
    already; holding the rig exactly at the signer's angle there would turn the palm away
    from the data in every frame of a clip whose wrist keypoints are off, e.g. MediaPipe's
    pose wrist against its hand model); +-inf where the source's angle is not `measured`
    ((T,))."""
    src = np.asarray(source_angles, dtype=np.float64)
    # aimed TOLERANCE_DEG inside, so what the tolerance lets through still is within
    lo = np.where(src < limits[None, :, 0], src - SOURCE_SLACK_DEG, limits[None, :, 0] + TOLERANCE_DEG)
    hi = np.where(src > limits[None, :, 1], src + SOURCE_SLACK_DEG, limits[None, :, 1] - TOLERANCE_DEG)
    out = np.stack([lo, hi], axis=-1)
    out[~np.asarray(measured, bool)] = np.array([-np.inf, np.inf])
    return out


def excess(angles: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """(...) degrees outside `bounds` ((T, 2, 2), broadcast over leading axes of (..., T, 2)
    angles), flexion and deviation summed."""
    return (np.maximum(angles - bounds[..., 1], 0.0)
            + np.maximum(bounds[..., 0] - angles, 0.0)).sum(axis=-1)


def _spread(share: np.ndarray, frames: int = 2) -> np.ndarray:
    """Swivel shares dilated by `frames` either side, then smoothed: the elbow eases into and
    out of a swivel instead of jumping for one frame."""
    # slices, not np.pad / sliding windows: their call overhead was most of the cost on
    # ~100 frames
    out = share.copy()
    for k in range(1, frames + 1):          # the max over +-frames (edges held)
        np.maximum(out[k:], share[:-k], out=out[k:])
        np.maximum(out[:-k], share[k:], out=out[:-k])
    return np.maximum(smooth3(smooth3(out)), share)


def bends_too_far(elbow: np.ndarray, wrist: np.ndarray,
                  palm: tuple[np.ndarray, np.ndarray, np.ndarray], bounds: np.ndarray) -> np.ndarray:
    """(T,) frames whose forearm (elbow -> wrist) meets the palm outside `bounds`."""
    return excess(wrist_angles(wrist - elbow, *palm), bounds) > TOLERANCE_DEG


def swivel_elbow(shoulder: np.ndarray, elbow: np.ndarray, wrist: np.ndarray,
                 ideal_elbow: np.ndarray, palm: tuple[np.ndarray, np.ndarray, np.ndarray],
                 bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(elbow (T, 3), share (T,)): the IK `elbow` turned about the shoulder -> `wrist` axis
    towards `ideal_elbow` (the elbow whose forearm runs along the signer's, same circle) by the
    smallest share of the way (0..1, sampled in 1/12 steps) that keeps the wrist angle within
    `bounds`; where none does, the share with the least excess. `palm`: (along, radial,
    palmar) (T, 3) each, in the same space."""
    need = bends_too_far(elbow, wrist, palm, bounds)
    share = np.zeros(len(elbow))
    if not need.any():                     # the common case: nothing to swivel
        return elbow, share
    axis = unit(wrist - shoulder)
    a = elbow - shoulder
    b = ideal_elbow - shoulder
    a_perp = a - np.sum(a * axis, -1, keepdims=True) * axis
    b_perp = b - np.sum(b * axis, -1, keepdims=True) * axis
    angle = np.arctan2(np.sum(cross(a_perp, b_perp) * axis, -1), np.sum(a_perp * b_perp, -1))
    # candidates only where the IK's elbow bends the wrist too far
    shares = np.linspace(0.0, 1.0, _STEPS + 1)[:, None]                   # (K, 1)
    ax, an = axis[need], angle[need]
    turn = axis_angle_matrix(np.broadcast_to(ax, (len(shares),) + ax.shape), shares * an)
    candidates = shoulder[need] + np.einsum("ktij,tj->kti", turn, a[need])  # (K, N, 3)
    ex = excess(wrist_angles(wrist[need] - candidates, *(v[need] for v in palm)), bounds[need])
    ok = ex <= TOLERANCE_DEG
    first = np.where(ok.any(axis=0), ok.argmax(axis=0), ex.argmin(axis=0))
    share[need] = shares[first, 0]
    share = _spread(share)
    rot = axis_angle_matrix(axis, share * angle)
    return shoulder + np.einsum("tij,tj->ti", rot, a), share


def clamp_hand(forearm: np.ndarray, along: np.ndarray, radial: np.ndarray, palmar: np.ndarray,
               bounds: np.ndarray, source_local: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(along, radial, turn): where the forearm (T, 3) meets the palm outside `bounds`, the
    palm turned by the smaller of two rotations that put the forearm's direction in the
    palm's frame within them: each angle clamped onto its bound, or the way from where it is
    towards `source_local` ((T, 3): the signer's forearm in the signer's palm frame, within
    the bounds by their construction) sampled in 1/16 steps, as far as needed; turn: (T, 3, 3) the rotation applied to the palm (identity where
    none), None when nothing was turned."""
    return clamp_hands([(forearm, along, radial, palmar, bounds, source_local)])[0]


def clamp_hands(hands: list[tuple]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """`clamp_hand` of several hands ((forearm, along, radial, palmar, bounds, source_local)
    each) in one pass over their frames stacked (every frame is its own: the same result as
    one call per hand, with fewer calls)."""
    sizes = [len(h[0]) for h in hands]
    forearm, along, radial, palmar, bounds, source_local = (
        np.concatenate([np.asarray(h[k], np.float64) for h in hands]) for k in range(6))
    f = unit(forearm)
    bad = excess(wrist_angles(f, along, radial, palmar), bounds) > TOLERANCE_DEG
    ends = np.cumsum(sizes)[:-1]
    if not bad.any():
        return [(h[1], h[2], None) for h in hands]
    along, radial, turn = _clamp_bad(f, bad, along, radial, palmar, bounds, source_local)
    return [(a, r, t if b.any() else None) for a, r, t, b in
            zip(np.split(along, ends), np.split(radial, ends), np.split(turn, ends),
                np.split(bad, ends))]


def _clamp_bad(f: np.ndarray, bad: np.ndarray, along: np.ndarray, radial: np.ndarray,
               palmar: np.ndarray, bounds: np.ndarray, source_local: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`clamp_hand`'s turn of the `bad` frames (f: the unit forearm)."""
    palm = np.stack([along, radial, palmar], axis=-1)[bad]                 # (B, 3, 3) columns
    local = np.einsum("bji,bj->bi", palm, f[bad])                         # f in palm coordinates
    goal = unit(np.asarray(source_local, np.float64)[bad])
    steps = np.linspace(0.0, 1.0, 17)[:, None, None]
    tries = unit((1 - steps) * local + steps * goal)                       # (K, B, 3), nlerp
    eye = np.broadcast_to(np.eye(3), (len(local), 3, 3))
    ex = excess(wrist_angles(tries, eye[..., 0], eye[..., 1], eye[..., 2]), bounds[bad])
    ok = ex <= TOLERANCE_DEG
    pick = np.where(ok.any(axis=0), ok.argmax(axis=0), len(steps) - 1)
    want = tries[pick, np.arange(len(local))]
    # Often nearer: each angle clamped onto its bound (`wrist_angles` inverted: direction
    # (1, -tan dev, -tan flex) in palm coordinates), where the forearm does not point back
    # along the palm (cos > 0) and the clamped angles stay below 89 deg.
    angles = wrist_angles(local, eye[..., 0], eye[..., 1], eye[..., 2])
    b = bounds[bad]
    clamped = np.clip(angles, b[..., 0], b[..., 1])
    box = unit(np.stack([np.ones(len(local)), -np.tan(np.radians(np.clip(clamped[:, 1], -89, 89))),
                         -np.tan(np.radians(np.clip(clamped[:, 0], -89, 89)))], axis=-1))
    box_ok = (local[:, 0] > 0) & (np.abs(clamped) < 89).all(axis=-1) \
        & (np.sum(box * local, -1) > np.sum(want * local, -1))
    want[box_ok] = box[box_ok]
    # new palm P' = P Q with Q want = local: then P'^T f = Q^T local = want
    q = rotation_between(want, local)
    turned = palm @ q
    turn = np.tile(np.eye(3), (len(f), 1, 1))
    turn[bad] = turned @ np.swapaxes(palm, -1, -2)                         # P' P^T
    along, radial = along.copy(), radial.copy()
    along[bad], radial[bad] = turned[..., 0], turned[..., 1]
    return along, radial, turn
