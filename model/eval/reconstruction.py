"""HLC tokenizer reconstruction on held-out clips: encode -> quantise -> decode, scored against
the clip itself (the ground truth the tokenizer never trained on).

Per clip: mean joint position error (shoulder widths, over detected joints) and, per hand, the
mean absolute error of its 15 finger-joint angles (core.kinematics: thumb cmc/mcp/ip, the
other fingers mcp/pip/dip; degrees, over frames where the recorded hand measures the angle),
plus the same error per finger joint.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ...core import kinematics as kin
from ...core.sequence import KeypointSequence
from ...core.skeleton import SIDES

FINGER_ANGLES: dict[str, np.ndarray] = {
    side: np.array([i for i, n in enumerate(kin.ANGLE_NAMES)
                    if n.startswith(side + "_") and not n.endswith(("elbow_flexion", "wrist_flexion",
                                                                    "wrist_deviation"))])
    for side in SIDES}


def reconstruct(model: Any, seq: KeypointSequence) -> np.ndarray:
    """(T, 50, 3) canonical joints of `seq` through the model's HLC (no phase, no text)."""
    import torch

    mult = int(model.cfg.frame_multiple)
    t = seq.num_frames
    pad = (-t) % mult
    joints = np.concatenate([seq.joints, np.repeat(seq.joints[-1:], pad, 0)]) if pad else seq.joints
    x = torch.from_numpy(np.asarray(joints, np.float32))[None]
    m = torch.from_numpy(np.ones(joints.shape[0], dtype=bool))[None]
    with torch.no_grad():
        rec = model.reconstruct(model.normalise(x), m, use_phase=False)
        out = model.denormalise(rec.features)[0].numpy()
    return out[:t].astype(np.float64)


def clip_errors(pred: np.ndarray, seq: KeypointSequence) -> dict[str, Any]:
    true = seq.joints.astype(np.float64)
    mask = seq.mask
    dist = np.linalg.norm(pred - true, axis=-1)
    out: dict[str, Any] = {"joint_error": float(dist[mask].mean()) if mask.any() else float("nan")}
    measured = kin.angle_mask(mask)
    err = np.abs(kin.joint_angles(pred) - kin.joint_angles(true))
    for side, cols in FINGER_ANGLES.items():
        m = measured[:, cols]
        out[f"{side}_finger_deg"] = float(err[:, cols][m].mean()) if m.any() else float("nan")
        out[f"{side}_per_joint_deg"] = [float(err[m[:, k], c].mean()) if m[:, k].any()
                                        else float("nan") for k, c in enumerate(cols)]
        out[f"{side}_frames"] = int(m.all(axis=1).sum())
    return out


def mean_pose(seqs: Sequence[KeypointSequence]) -> np.ndarray:
    """(50, 3) the mean detected pose: the baseline that knows no clip (a held-still pose)."""
    joints = np.concatenate([s.joints for s in seqs]).astype(np.float64)
    seen = np.concatenate([s.mask for s in seqs])[..., None]
    return (joints * seen).sum(0) / np.maximum(seen.sum(0), 1)


def summarise(model: Any, clips: Sequence[KeypointSequence]) -> dict[str, Any]:
    """Means over clips (NaN-skipping: a hand never seen in a clip does not count). `model`
    may be a (50, 3) pose instead: that pose held still is scored (the baseline)."""
    if isinstance(model, np.ndarray):
        rows = [clip_errors(np.broadcast_to(model, s.joints.shape), s) for s in clips]
    else:
        rows = [clip_errors(reconstruct(model, s), s) for s in clips]
    out: dict[str, Any] = {"clips": len(rows), "frames": int(sum(s.num_frames for s in clips))}
    for key in ("joint_error", "left_finger_deg", "right_finger_deg"):
        vals = np.array([r[key] for r in rows], float)
        out[key] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    both = np.array([[r["left_finger_deg"], r["right_finger_deg"]] for r in rows], float)
    out["finger_deg"] = float(np.nanmean(both)) if np.isfinite(both).any() else float("nan")
    for side in SIDES:
        per = np.array([r[f"{side}_per_joint_deg"] for r in rows], float)
        names = [kin.ANGLE_NAMES[c][len(side) + 1:] for c in FINGER_ANGLES[side]]
        with np.errstate(all="ignore"):
            means = np.nanmean(per, axis=0) if per.size else np.full(len(names), np.nan)
        out[f"{side}_per_joint_deg"] = {n: round(float(v), 2) for n, v in zip(names, means)}
    return out


__all__ = ["reconstruct", "clip_errors", "summarise", "mean_pose", "FINGER_ANGLES"]
