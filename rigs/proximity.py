"""Place mode: keep how near each hand is to the face and to the chest (pure numpy).

Place mode puts the WRIST where the signer's is, but the rig's hand has its own size (the MPFB
palm is 0.30 shoulder widths long, the signers' ~0.24), so a fingertip that stops short of the
signer's chin can touch the rig's, and one at the signer's chest can stay off the rig's. Here
the hand's nearest point (wrist, MCPs, tips) to a body part keeps the signer's distance, in
each body's own shoulder widths, to within TOLERANCE: where the rig's differs by more, the
whole hand moves by the excess along the direction that changes that distance (so the wrist
moves no more than needed, and MAX_SHIFT at most); fully while the signer's hand is within
NEAR of the part, easing out (smoothstep) by FAR. No contact threshold: distances are kept, whatever a contact is
taken to be. And no new contact: where the signer's hand is at least FLOOR from a part, the rig's is
pushed out to FLOOR, at any distance of the signer's (neither the fade nor MAX_SHIFT
apply), by MAX_FLOOR_SHIFT at most.

Body parts, in body coordinates (origin mid-shoulders, axes left / up / forward, unit = that
body's shoulder width):
  face     the nose (the signer's keypoint; the rig's nose, RetargetOptions.rig_nose)
  sternum  the segment STERNUM (from below the neck to the bottom of the breastbone, on the
           chest's midline), the same on both bodies
The two are solved together by a few rounds (a hand moved off the face must not land on the
chest). Hand-to-hand contacts are kept by the solver's own `_contact_shift`.
"""
from __future__ import annotations

import numpy as np

from ..core.rotations import unit

NEAR = 0.35              # sw: distances kept below this ...
FAR = {"sternum": 0.55, "face": 0.75}   # ... and not at all beyond these (the face's
#   reach is longer: the face anchor of place mode moves hands near the signer's face by the
#   two noses' offset, and a hand just beyond its fade can land nearer the rig's face)
TOLERANCE = 0.02         # sw: a distance within this of the signer's is left alone
STERNUM = (np.array([0.0, -0.15, 0.1]), np.array([0.0, -0.85, 0.1]))   # body coordinates
ROUNDS = 2
MAX_SHIFT = 0.05         # sw: the most a hand is moved (where face and chest ask for more,
#                          the two bodies' proportions disagree and the wrist stays near its place)
FLOOR = 0.27             # sw: where the signer's hand is at least this far from a part, so is
#   the rig's, whatever the distance fade and MAX_SHIFT (no new contact: a
#   bigger hand, or a face further forward than the signer's, would otherwise touch it; a
#   hand this far from the nose or the sternum clears a face or a chest)
MAX_FLOOR_SHIFT = 0.08   # sw: the most the floor moves a hand (beyond MAX_SHIFT's keeping)


def weight(d: np.ndarray, part: str) -> np.ndarray:
    x = np.clip((np.asarray(d, np.float64) - NEAR) / (FAR[part] - NEAR), 0.0, 1.0)
    return 1.0 - x * x * (3 - 2 * x)


def _nearest(gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance (T,), unit direction (T, 3)) of the shortest of (T, K, 3) gap vectors
    (NaN rows: points the hand has no bone for)."""
    d = np.sqrt(np.sum(gap * gap, axis=-1))
    bad = np.isnan(d)
    k = np.argmin(np.where(bad, np.inf, d), axis=1)
    t = np.arange(len(gap))
    g = gap[t, k]
    # a row with no point at all: zero direction (np.nan_to_num's result, without its cost)
    return d[t, k], unit(np.where(bad[t, k, None], 0.0, g))


def _nearest_distance(gap: np.ndarray) -> np.ndarray:
    """`_nearest`'s distance alone (NaN where no point has a bone)."""
    d = np.sqrt(np.sum(gap * gap, axis=-1))
    nearest = np.where(np.isnan(d), np.inf, d).min(axis=1)
    return np.where(np.isinf(nearest), d[:, 0], nearest)


def _segment_gaps(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip(((points - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return points - (a + s[..., None] * ab)


def to_point(points: np.ndarray, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest distance of (T, K, 3) points to a (T, 3) anchor, and the direction in which
    moving the hand increases it."""
    return _nearest(points - anchor[:, None])


def to_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest distance of (T, K, 3) points to the segment a-b ((3,) each), and the direction
    in which moving the hand increases it."""
    return _nearest(_segment_gaps(points, a, b))


def source_distances(src_points: np.ndarray, src_nose: np.ndarray | None
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """The signer's (T,) nearest distances of (T, K, 3) hand points to the sternum and to the
    nose (None without a nose), body coordinates."""
    return (_nearest_distance(_segment_gaps(src_points, *STERNUM)),
            None if src_nose is None else _nearest_distance(src_points - src_nose[:, None]))


def keep_distances(src_points: np.ndarray, src_nose: np.ndarray | None,
                   rig_points: np.ndarray, rig_nose: np.ndarray | None,
                   src_distances: tuple[np.ndarray, np.ndarray | None] | None = None
                   ) -> np.ndarray:
    """(T, 3) shift (rig body coordinates) of a hand whose (T, K, 3) points sit at `rig_points`
    so that its nearest distances to the rig's face and sternum are within TOLERANCE of the
    signer's (`src_points`, `src_nose` in the signer's body coordinates; `src_distances`:
    their `source_distances` where the caller has them already; `rig_nose`: (3,) or (T, 3))."""
    frames = len(rig_points)
    if src_distances is None:
        src_distances = source_distances(src_points, src_nose)
    want = [src_distances[0]]
    nose = None
    if src_nose is not None and rig_nose is not None:
        nose = np.broadcast_to(rig_nose, (frames, 3))
        want.append(src_distances[1])

    def measure(part: int, points: np.ndarray, rows: np.ndarray | slice) -> tuple:
        return to_segment(points, *STERNUM) if part == 0 else to_point(points, nose[rows])

    weights = [weight(d, part) for d, part in zip(want, ("sternum", "face"))]
    shift = np.zeros((frames, 3))
    # distances are kept only where a weight is not 0 (rows are independent: solved apart)
    rows = np.flatnonzero(np.any([w > 0 for w in weights], axis=0))
    if rows.size:
        points, kept = rig_points[rows], np.zeros((rows.size, 3))
        for _ in range(ROUNDS):
            for part, (d_src, w) in enumerate(zip(want, weights)):
                d, direction = measure(part, points + kept[:, None], rows)
                off = d_src[rows] - d
                excess = np.sign(off) * np.maximum(np.abs(off) - TOLERANCE, 0.0)
                kept += (w[rows] * excess)[:, None] * direction
        size = np.linalg.norm(kept, axis=-1, keepdims=True)
        shift[rows] = kept * np.minimum(1.0, MAX_SHIFT / np.maximum(size, 1e-12))
    every = slice(None)
    for part, d_src in enumerate(want):
        d, direction = measure(part, rig_points + shift[:, None], every)
        push = np.where(d_src >= FLOOR, np.clip(FLOOR - d, 0.0, MAX_FLOOR_SHIFT), 0.0)
        shift += push[:, None] * direction
    return shift
