"""Sequence metrics in numpy (spec "Evaluation").

All joint arrays are (T, 50, 3) canonical (shoulder widths, 25 fps).
    dtw_mje      mean joint error along the dynamic-time-warping path (0 for identical)
    jerk         mean norm of the third time difference, per frame (core.kinematics.jerk)
    kvr          share of frames with every bone within 5 % of the per-sequence median and
                 every angle inside the limits (core.kals.kvr, the one KALS implementation)
    ras          Pearson correlation of a predicted speed signal (phase speed) and true motion
                 speed, after resampling the prediction to the true length
    hsic         biased HSIC with Gaussian kernels (median bandwidth), as model/losses.py
    frechet_distance  between two Gaussian feature distributions (FGD's core)
    bleu / rouge_l    corpus BLEU-1..4 (cumulative, brevity penalty) and mean ROUGE-L F
"""
from __future__ import annotations

import collections
import math
from typing import Sequence

import numpy as np

from ...core import kals
from ...core import kinematics as kin
from ...core.skeleton import BONES, LEFT_HAND, RIGHT_HAND


def frame_distances(a: np.ndarray, b: np.ndarray, mask_a: np.ndarray | None = None,
                    mask_b: np.ndarray | None = None) -> np.ndarray:
    """(Ta, Tb) mean Euclidean joint distance between every frame of a and every frame of b,
    over the joints detected in both (all joints when no masks)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    diff = np.linalg.norm(a[:, None] - b[None], axis=-1)  # (Ta, Tb, J)
    if mask_a is None and mask_b is None:
        return diff.mean(axis=-1)
    ma = np.ones(a.shape[:2], bool) if mask_a is None else np.asarray(mask_a, bool)
    mb = np.ones(b.shape[:2], bool) if mask_b is None else np.asarray(mask_b, bool)
    both = ma[:, None] & mb[None]
    count = both.sum(-1)
    return np.where(count > 0, (diff * both).sum(-1) / np.maximum(count, 1), 0.0)


def dtw(cost: np.ndarray) -> tuple[float, int]:
    """Total cost and length of the cheapest monotone warping path through a (Ta, Tb) cost
    matrix (steps (1,0), (0,1), (1,1)); rows are vectorised with a running minimum."""
    cost = np.asarray(cost, dtype=np.float64)
    ta, tb = cost.shape
    acc = np.full((ta, tb), np.inf)
    steps = np.zeros((ta, tb), dtype=np.int64)
    acc[0] = np.cumsum(cost[0])
    steps[0] = np.arange(1, tb + 1)
    for i in range(1, ta):
        prev, prev_steps = acc[i - 1], steps[i - 1]
        # best arrival at (i, j) from the row above: (i-1, j) or (i-1, j-1)
        diag = np.concatenate([[np.inf], prev[:-1]])
        diag_steps = np.concatenate([[0], prev_steps[:-1]])
        from_above = np.where(diag <= prev, diag, prev)
        above_steps = np.where(diag <= prev, diag_steps, prev_steps)
        entry = cost[i] + from_above
        # then moving right along row i: acc[i, j] = min_k<=j entry[k] + sum(cost[i, k+1..j])
        c = np.cumsum(cost[i])
        key = entry - c
        best_k = _argmin_accumulate(key)
        acc[i] = key[best_k] + c
        steps[i] = above_steps[best_k] + 1 + (np.arange(tb) - best_k)
    return float(acc[-1, -1]), int(steps[-1, -1])


def _argmin_accumulate(values: np.ndarray) -> np.ndarray:
    """Index of the running minimum of `values` (first occurrence)."""
    running = np.minimum.accumulate(values)
    is_new = np.concatenate([[True], values[1:] < running[:-1]])
    idx = np.where(is_new, np.arange(values.size), 0)
    return np.maximum.accumulate(idx)


def dtw_mje(pred: np.ndarray, true: np.ndarray, pred_mask: np.ndarray | None = None,
            true_mask: np.ndarray | None = None) -> float:
    """DTW mean joint error: the DTW path's summed per-frame mean joint distance divided by
    the path length (shoulder widths). 0 for identical sequences."""
    total, length = dtw(frame_distances(pred, true, pred_mask, true_mask))
    return total / max(length, 1)


def jerk(joints: np.ndarray) -> float:
    """Mean norm of the third time difference (per-frame units)."""
    return kin.jerk(joints)


def kvr(joints: np.ndarray, mask: np.ndarray | None = None, limits: np.ndarray | None = None
        ) -> float:
    """Kinematic validity rate through core.kals (limits default: the calibrated ones)."""
    thresholds = kals.KalsThresholds(limits=kals.calibrated_limits() if limits is None else limits)
    return float(kals.kvr(np.asarray(joints, dtype=np.float64), mask, thresholds=thresholds))


def bone_deviation_pct(joints: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean |bone length / its per-sequence median - 1| in %, over frames and seen bones (the
    quantity KVR's 5 % bone rule thresholds; core.kals.check's bone_error)."""
    result = kals.check(np.asarray(joints, dtype=np.float64), mask,
                        thresholds=kals.KalsThresholds(torso_margin=None))
    err = np.abs(result.bone_error)
    return float(100.0 * np.nanmean(err)) if np.isfinite(err).any() else 0.0


_HAND_BONES = np.array([LEFT_HAND.start <= child < LEFT_HAND.stop
                        or RIGHT_HAND.start <= child < RIGHT_HAND.stop for _, child in BONES])


def kvr_rules(joints: np.ndarray, mask: np.ndarray | None = None,
              limits: np.ndarray | None = None) -> dict[str, float]:
    """KVR's two rules apart, from the same core.kals.check as `kvr` (so kvr <= both shares):
    bone_rule_pct = % frames with every seen bone within the tolerance of its median,
    angle_rule_pct = % frames with every measured angle inside the limits (both over the frames
    with something measured, as KVR), bones_off = mean
    number of bones per frame beyond the tolerance (of `bones_seen` seen ones). KVR is 0 as
    soon as one bone per frame is off; bones_off shows how far a take is from the rule,
    bones_off_hands / bones_off_body split it into the 40 finger/palm bones and the 7 others."""
    thresholds = kals.KalsThresholds(limits=kals.calibrated_limits() if limits is None else limits,
                                     torso_margin=None)
    result = kals.check(np.asarray(joints, dtype=np.float64), mask, thresholds=thresholds)
    # over the frames KVR counts: those with something measured
    measured = np.ones(result.frame_valid.shape, bool) if result.frame_measured is None \
        else result.frame_measured
    seen = np.isfinite(result.bone_error)[measured]
    off = seen & (np.abs(np.nan_to_num(result.bone_error[measured])) > thresholds.bone_tolerance)
    angles_ok = ~(result.angle_excess[measured] > 0).any(axis=1)
    frames = max(off.shape[0], 1)
    return {"bone_rule_pct": float(100.0 * (~off.any(axis=1)).sum() / frames),
            "angle_rule_pct": float(100.0 * angles_ok.sum() / frames),
            "bones_off": float(off.sum(axis=1).mean()) if off.size else 0.0,
            "bones_off_hands": float(off[:, _HAND_BONES].sum(axis=1).mean()) if off.size else 0.0,
            "bones_off_body": float(off[:, ~_HAND_BONES].sum(axis=1).mean()) if off.size else 0.0,
            "bones_seen": float(seen.sum(axis=1).mean()) if seen.size else 0.0}


def angle_violation_pct(joints: np.ndarray, mask: np.ndarray | None = None,
                        limits: np.ndarray | None = None) -> float:
    """Share (%) of measured (frame, angle) pairs outside the limits (default: calibrated)."""
    joints = np.asarray(joints, dtype=np.float64)
    mask = np.ones(joints.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    limits = kals.calibrated_limits() if limits is None else limits
    measured = kin.angle_mask(mask)
    bad = kin.angle_violations(kin.joint_angles(joints), limits) > 0
    return float(100.0 * (bad & measured).sum() / max(int(measured.sum()), 1))


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if a.size != b.size:
        raise ValueError(f"pearson needs equal sizes, got {a.size} and {b.size}")
    a, b = a - a.mean(), b - b.mean()
    denom = math.sqrt(float((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / denom) if denom > 0 else 0.0


def resample_1d(values: np.ndarray, length: int) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == length:
        return values
    if values.size == 1:
        return np.full(length, values[0])
    return np.interp(np.linspace(0, values.size - 1, length), np.arange(values.size), values)


def ras(pred_speed: np.ndarray, true_joints: np.ndarray) -> float:
    """Rhythm alignment score: Pearson of the predicted speed signal (phase increments, or a
    method's own joint speed) and the true sequence's joint speed, time-normalised."""
    true_speed = kin.speed(true_joints)
    if true_speed.size < 2:
        return 0.0
    return pearson(resample_1d(pred_speed, true_speed.size), true_speed)


def _gaussian_gram(x: np.ndarray) -> np.ndarray:
    sq = (x * x).sum(-1)
    d = np.maximum(sq[:, None] + sq[None] - 2.0 * x @ x.T, 0.0)
    off = d[~np.eye(d.shape[0], dtype=bool)]
    sigma2 = max(float(np.median(off)), 1e-6) if off.size else 1.0
    return np.exp(-d / (2.0 * sigma2))


def hsic(a: np.ndarray, b: np.ndarray, max_samples: int = 512, seed: int = 0) -> float:
    """Biased HSIC tr(K H L H) / (n-1)^2 between paired rows of a (N, Da) and b (N, Db)."""
    a = np.asarray(a, dtype=np.float64).reshape(len(a), -1)
    b = np.asarray(b, dtype=np.float64).reshape(len(b), -1)
    if a.shape[0] != b.shape[0]:
        raise ValueError("hsic needs paired samples (same number of rows)")
    n = a.shape[0]
    if n < 4:
        return 0.0
    if n > max_samples:
        idx = np.random.default_rng(seed).choice(n, max_samples, replace=False)
        a, b, n = a[idx], b[idx], max_samples
    k, l = _gaussian_gram(a), _gaussian_gram(b)
    h = np.eye(n) - 1.0 / n
    return float(np.trace(k @ h @ l @ h) / (n - 1) ** 2)


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray,
                     sigma2: np.ndarray) -> float:
    """||mu1 - mu2||^2 + tr(S1 + S2 - 2 (S1 S2)^(1/2)) (Heusel et al. 2017)."""
    from scipy import linalg

    diff = np.asarray(mu1, float) - np.asarray(mu2, float)
    covmean, _ = linalg.sqrtm(np.asarray(sigma1, float) @ np.asarray(sigma2, float), disp=False)
    if not np.isfinite(covmean).all():
        eps = np.eye(len(mu1)) * 1e-6
        covmean = linalg.sqrtm((sigma1 + eps) @ (sigma2 + eps))
    covmean = np.real(covmean)
    return float(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * np.trace(covmean))


def feature_statistics(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    features = np.asarray(features, dtype=np.float64)
    if features.shape[0] < 2:
        raise ValueError("need at least two feature vectors for a covariance")
    return features.mean(0), np.cov(features, rowvar=False)


# ---------------------------------------------------------------- text metrics


def _ngrams(tokens: Sequence[str], n: int) -> collections.Counter:
    return collections.Counter(tuple(tokens[i:i + n]) for i in range(len(tokens) - n + 1))


def bleu(hypotheses: Sequence[Sequence[str]], references: Sequence[Sequence[str]],
         max_n: int = 4) -> dict[str, float]:
    """Corpus BLEU-1..max_n (cumulative geometric means, brevity penalty, no smoothing), in
    [0, 1], from tokenised hypotheses and one reference each."""
    if len(hypotheses) != len(references):
        raise ValueError("bleu needs one reference per hypothesis")
    matches = [0] * max_n
    totals = [0] * max_n
    hyp_len = ref_len = 0
    for hyp, ref in zip(hypotheses, references):
        hyp_len += len(hyp)
        ref_len += len(ref)
        for n in range(1, max_n + 1):
            h, r = _ngrams(hyp, n), _ngrams(ref, n)
            matches[n - 1] += sum(min(c, r[g]) for g, c in h.items())
            totals[n - 1] += max(len(hyp) - n + 1, 0)
    bp = 1.0 if hyp_len > ref_len else (math.exp(1 - ref_len / hyp_len) if hyp_len else 0.0)
    out = {}
    log_sum = 0.0
    for n in range(1, max_n + 1):
        p = matches[n - 1] / totals[n - 1] if totals[n - 1] else 0.0
        log_sum = log_sum + (math.log(p) if p > 0 else -math.inf)
        out[f"bleu{n}"] = bp * math.exp(log_sum / n) if log_sum > -math.inf else 0.0
    return out


def _lcs(a: Sequence[str], b: Sequence[str]) -> int:
    prev = [0] * (len(b) + 1)
    for x in a:
        cur = [0]
        for j, y in enumerate(b):
            cur.append(prev[j] + 1 if x == y else max(prev[j + 1], cur[j]))
        prev = cur
    return prev[-1]


def rouge_l(hypotheses: Sequence[Sequence[str]], references: Sequence[Sequence[str]],
            beta: float = 1.2) -> float:
    """Mean sentence ROUGE-L F-score (LCS based, beta 1.2 as in the COCO caption tools)."""
    scores = []
    for hyp, ref in zip(hypotheses, references):
        lcs = _lcs(hyp, ref)
        if lcs == 0:
            scores.append(0.0)
            continue
        p, r = lcs / len(hyp), lcs / len(ref)
        scores.append((1 + beta ** 2) * p * r / (r + beta ** 2 * p))
    return float(np.mean(scores)) if scores else 0.0
