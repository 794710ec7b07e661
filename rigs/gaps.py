"""What the retargeter does where a hand is not tracked (pure numpy).

Policy, per hand: a gap of at most `short` frames is bridged by interpolating the hand's bone
rotations between the tracked frames on either side (slerp, the shorter arc); a longer gap
eases, over `ease` frames, from the last tracked pose to the rig's neutral (rest) hand, holds
it, and eases back into the next tracked pose. Nothing is extrapolated from a missing or
degenerate keypoint, so missing data can never cause a rotation jump: the largest step
between neighbouring frames inside a gap is the interpolated one, or the ease.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.skeleton import HAND_START, SIDES
from .ik import slerp

# Wrist and the four finger MCPs: without them a hand has no palm frame.
PALM_POINTS = (0, 5, 9, 13, 17)


@dataclasses.dataclass
class GapPlan:
    """Per frame: the tracked frames to interpolate between (prev, next; both = t where
    tracked), the blend between them (alpha) and the weight of the neutral pose (neutral)."""

    prev: np.ndarray
    next: np.ndarray
    alpha: np.ndarray
    neutral: np.ndarray
    untracked: np.ndarray
    short_gaps: int = 0
    long_gaps: int = 0
    # the tracked frames the gaps are bridged from (sorted): what `gap_rotations` takes the
    # rotations of, so a caller converts those frames only
    bridge: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=int))
    # per frame: the frame of its gap where the neutral weight peaks (itself outside long
    # gaps): the pose there decides, for the whole gap, which way round it eases to rest
    peak: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=int))


def hands_tracked(mask: np.ndarray) -> np.ndarray:
    """(T, 2) True where the palm points of the left / right hand are all seen."""
    mask = np.asarray(mask, dtype=bool)
    return np.stack([mask[:, [HAND_START[s] + k for k in PALM_POINTS]].all(axis=1)
                     for s in SIDES], axis=-1)


def plan_gaps(tracked: np.ndarray, short: int, ease: int) -> GapPlan:
    """The plan for one hand's (T,) tracked flags (see the module docstring)."""
    tracked = np.asarray(tracked, dtype=bool)
    T = len(tracked)
    t = np.arange(T)
    prev, nxt = t.copy(), t.copy()
    alpha, neutral = np.zeros(T), np.zeros(T)
    plan = GapPlan(prev, nxt, alpha, neutral, ~tracked, peak=t.copy())
    # all tracked: no gap; none tracked: nothing to bridge from (each frame its own)
    partly = tracked.any() and not tracked.all()
    edges = np.flatnonzero(np.diff(np.r_[0, (~tracked).astype(np.int8), 0])) if partly else []
    for a, b in zip(edges[::2], edges[1::2]):          # untracked frames a .. b-1
        before = a - 1 if a > 0 else None
        after = b if b < T else None
        span = np.arange(a, b)
        prev[span] = before if before is not None else after
        nxt[span] = after if after is not None else before
        if before is not None and after is not None:
            alpha[span] = (span - before) / (after - before)
        if b - a <= short and before is not None and after is not None:
            plan.short_gaps += 1
            continue
        plan.long_gaps += 1
        # Distance (frames) into the gap from its nearest tracked edge; open ends count as
        # far from an edge only on the side that has one.
        d_in = span - a + 1 if before is not None else np.full(len(span), ease)
        d_out = b - span if after is not None else np.full(len(span), ease)
        x = np.clip(np.minimum(d_in, d_out) / max(ease, 1), 0.0, 1.0)
        neutral[span] = x * x * (3 - 2 * x)            # smoothstep: no kink at the edges
        plan.peak[span] = a + int(np.argmax(neutral[span]))
    plan.bridge = np.unique(np.concatenate([prev[plan.untracked], nxt[plan.untracked]]))
    return plan


def gap_rotations(bridge: np.ndarray, plan: GapPlan, neutral: bool = True) -> np.ndarray:
    """(..., G, 4) wxyz rotations of the plan's G untracked frames, from `bridge` (..., F, 4):
    the rotations at `plan.bridge` (a caller converts those frames only): each gap
    frame interpolated between its tracked neighbours, then blended towards identity (the
    rest pose) by `plan.neutral` (skipped with neutral=False)."""
    gap = plan.untracked
    where = np.searchsorted(plan.bridge, np.arange(len(gap)))
    a = bridge[..., where[plan.prev[gap]], :]
    b = bridge[..., where[plan.next[gap]], :]
    mid = slerp(a, b, np.broadcast_to(plan.alpha[gap], a.shape[:-1]))
    if neutral:
        # One way round to the rest pose per gap, the one the pose at the gap's peak takes:
        # slerp's shorter arc swaps sides where the interpolated pose passes half a turn from
        # rest (a finger bent 155 deg backwards at a gap's edge did), a jump of up to 180 deg
        # between two untracked frames.
        frames = np.flatnonzero(gap)
        sign = np.where(mid[..., np.searchsorted(frames, plan.peak[gap]), 0] < 0, -1.0, 1.0)
        # (a pose exactly at the far end of that arc, a full turn from rest, has no arc:
        # the shorter one there)
        sign = np.where(mid[..., 0] * sign < -0.999999, -sign, sign)
        rest = np.zeros_like(mid)
        rest[..., 0] = sign
        mid = slerp(mid, rest, np.broadcast_to(plan.neutral[gap], mid.shape[:-1]), shorter=False)
    return mid


def apply_plan(quats: np.ndarray, plan: GapPlan, neutral: bool = True) -> np.ndarray:
    """(..., T, 4) wxyz rotations with the plan applied (`gap_rotations` on the untracked
    frames, the tracked ones as they are)."""
    q = np.asarray(quats, dtype=np.float64)
    gap = plan.untracked
    if not gap.any():
        return q
    out = q.copy()
    out[..., gap, :] = gap_rotations(q[..., plan.bridge, :], plan, neutral)
    return out


def untracked_spans(untracked: np.ndarray, fps: float) -> list[dict]:
    """The (T, 2) left/right untracked mask of a RetargetResult as spans for the KALS report
    and panel's own "untracked" category: [{"category": "untracked", "side", "start",
    "stop" (frames, stop exclusive), "start_s", "stop_s"}], in time order. Not errors: frames
    the source did not see, shown so nobody reads the eased hand as the signer's."""
    spans = []
    untracked = np.asarray(untracked, dtype=bool)
    for i, side in enumerate(SIDES):
        if untracked.ndim != 2 or untracked.shape[1] != 2:
            break
        edges = np.flatnonzero(np.diff(np.r_[0, untracked[:, i].astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            spans.append({"category": "untracked", "side": side, "start": int(a), "stop": int(b),
                          "start_s": round(a / fps, 3), "stop_s": round(b / fps, 3)})
    return sorted(spans, key=lambda s: (s["start"], s["side"]))
