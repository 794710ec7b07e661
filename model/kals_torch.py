"""KALS losses in torch: the definitions of core/kinematics.py, differentiable.

Same bones (core.skeleton.BONES), same angle list and order (core.kinematics.ANGLE_NAMES), same
formulas (elbow = angle between upper arm and forearm; wrist flexion/deviation = forearm seen
in the palm frame; finger joints = angle between consecutive segments) and the same limits,
so a loss of zero here means a valid frame for core.kals. Unsigned angles use
atan2(|u x v|, u . v), which equals numpy's arccos of the normalised dot product but has a
finite gradient at 0 and 180 degrees. tests/test_model_kals.py checks both agree on real data.

L_KALS = w_bone L_bone + w_angle L_angle + w_sym L_sym   (defaults 1.0 / 0.5 / 0.5)
L_bone is relative to the reference length by default (see bone_loss); L_sym is gated per frame.
"""
from __future__ import annotations


import numpy as np
import torch

from ..core import kinematics as kin
from ..core.skeleton import (ARM_JOINTS, BONES, FINGER_CHAINS, HAND_START, MIRROR_INDEX, SIDES)

_EPS = 1e-8
_PARENTS = torch.tensor([p for p, _ in BONES])
_CHILDREN = torch.tensor([c for _, c in BONES])
_MIRROR = torch.as_tensor(MIRROR_INDEX)


def bone_lengths(joints: torch.Tensor) -> torch.Tensor:
    """(..., B) like core.kinematics.bone_lengths."""
    v = joints[..., _CHILDREN.to(joints.device), :] - joints[..., _PARENTS.to(joints.device), :]
    return torch.sqrt((v * v).sum(-1) + _EPS ** 2)


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / torch.clamp(torch.linalg.norm(v, dim=-1, keepdim=True), min=_EPS)


def _angle_between(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    u, v = _unit(u), _unit(v)
    cross = torch.linalg.cross(u, v, dim=-1)
    sin = torch.sqrt((cross * cross).sum(-1) + 1e-15)
    cos = (u * v).sum(-1)
    return torch.rad2deg(torch.atan2(sin, cos))


def palm_frame(joints: torch.Tensor, side: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    root = HAND_START[side]
    wrist = joints[..., root, :]
    along = _unit(joints[..., root + 9, :] - wrist)
    across = joints[..., root + 5, :] - joints[..., root + 17, :]
    radial = _unit(across - (across * along).sum(-1, keepdim=True) * along)
    if side == "right":
        palmar = torch.linalg.cross(radial, along, dim=-1)
    else:
        palmar = torch.linalg.cross(along, radial, dim=-1)
    return along, radial, palmar


def joint_angles(joints: torch.Tensor) -> torch.Tensor:
    """(..., A) degrees in core.kinematics.ANGLE_NAMES order."""
    cols: list[torch.Tensor] = []
    for side in SIDES:
        shoulder, elbow, wrist_arm = ARM_JOINTS[side]
        upper = joints[..., elbow, :] - joints[..., shoulder, :]
        fore = joints[..., wrist_arm, :] - joints[..., elbow, :]
        cols.append(_angle_between(upper, fore))
        along, radial, palmar = palm_frame(joints, side)
        forearm = _unit(fore)
        cos_part = (forearm * along).sum(-1)
        cols.append(torch.rad2deg(torch.atan2(-(forearm * palmar).sum(-1), cos_part)))
        cols.append(torch.rad2deg(torch.atan2(-(forearm * radial).sum(-1), cos_part)))
        root = HAND_START[side]
        for chain in FINGER_CHAINS.values():
            points = [root] + [root + local for local in chain]
            for k in range(3):
                a, b, c = points[k], points[k + 1], points[k + 2]
                cols.append(_angle_between(joints[..., b, :] - joints[..., a, :],
                                           joints[..., c, :] - joints[..., b, :]))
    out = torch.stack(cols, dim=-1)
    assert out.shape[-1] == kin.NUM_ANGLES
    return out


def reference_bone_lengths(joints: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """(B_batch, NB) per-sequence median bone length over frames where the bone was seen;
    joints (B, T, 50, 3), mask (B, T, 50). Unseen bones get NaN (they are then ignored)."""
    lengths = bone_lengths(joints)
    if mask is None:
        seen = torch.ones_like(lengths, dtype=torch.bool)
    else:
        seen = mask[..., _PARENTS.to(mask.device)] & mask[..., _CHILDREN.to(mask.device)]
    return _median_over_time(lengths, seen)


def _median_over_time(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """numpy's median (mean of the two middle values for even counts) over axis 1 of
    (B, T, K), using only `valid` entries; NaN where none is valid."""
    big = torch.finfo(values.dtype).max
    ordered = torch.sort(torch.where(valid, values, torch.full_like(values, big)), dim=1).values
    n = valid.sum(1)                                     # (B, K)
    lo = ((n - 1).clamp_min(0) // 2).unsqueeze(1)
    hi = (n // 2).clamp_max(values.shape[1] - 1).unsqueeze(1)
    med = 0.5 * (ordered.gather(1, lo) + ordered.gather(1, hi)).squeeze(1)
    return torch.where(n > 0, med, torch.full_like(med, float("nan")))


def bone_loss(joints: torch.Tensor, reference: torch.Tensor,
              frame_mask: torch.Tensor | None = None, relative: bool = True) -> torch.Tensor:
    """mean over frames of sum over bones (||x_i - x_j|| - l_ref)^2; reference (B, NB).

    relative (default): each term divided by l_ref^2, i.e. ((l - l_ref) / l_ref)^2.
    Decision: the spec's absolute form weights a bone by its length squared, so the 3-5 cm
    finger bones (the ones that break KVR's 5 % rule) added ~1e-5 to the loss and KALS had no
    measurable effect; the relative form penalises a 5 % error on every bone alike, the
    scale KVR judges them on."""
    known = ~torch.isnan(reference)
    # NaN (unseen) references are swapped for 1 before the arithmetic: a NaN inside the
    # discarded branch of torch.where would still poison the gradient
    ref = torch.where(known, reference, torch.ones_like(reference)).unsqueeze(1)
    err = (bone_lengths(joints) - ref) ** 2
    if relative:
        err = err / torch.clamp(ref, min=1e-3) ** 2
    err = torch.where(known.unsqueeze(1), err, torch.zeros_like(err)).sum(-1)
    return _masked_mean(err, frame_mask)


def angle_loss(joints: torch.Tensor, limits: torch.Tensor,
               frame_mask: torch.Tensor | None = None) -> torch.Tensor:
    """mean over frames of sum_k (ReLU(theta - max) + ReLU(min - theta))^2, in radians."""
    theta = joint_angles(joints)
    excess = torch.relu(theta - limits[:, 1]) + torch.relu(limits[:, 0] - theta)
    err = (torch.deg2rad(excess) ** 2).sum(-1)
    return _masked_mean(err, frame_mask)


def mirror_sagittal(joints: torch.Tensor) -> torch.Tensor:
    reflected = joints[..., _MIRROR.to(joints.device), :]
    sign = torch.tensor([-1.0, 1.0, 1.0], dtype=joints.dtype, device=joints.device)
    return reflected * sign


def symmetry_error(joints: torch.Tensor) -> torch.Tensor:
    """(..., 50) as core.kinematics.symmetry_error."""
    return torch.linalg.norm(mirror_sagittal(joints) - joints, dim=-1)


def symmetry_loss(joints: torch.Tensor, symmetric: torch.Tensor,
                  frame_mask: torch.Tensor | None = None) -> torch.Tensor:
    """sum_t 1_sym(t) ||M(x_left) - x_right||^2 (mean over frames); symmetric is the
    per-frame indicator (B, T) bool (core.kals.symmetric_frames), or (B,) for whole
    sequences."""
    err = ((mirror_sagittal(joints) - joints) ** 2).sum(-1).sum(-1) * 0.5  # each pair twice
    gate = symmetric.to(err.dtype)
    gate = gate.unsqueeze(1) if gate.dim() == 1 else gate[:, : err.shape[1]]
    return _masked_mean(err * gate, frame_mask)


def kals_loss(joints: torch.Tensor, reference: torch.Tensor, limits: torch.Tensor,
              symmetric: torch.Tensor, frame_mask: torch.Tensor | None = None,
              w_bone: float = 1.0, w_angle: float = 0.5, w_sym: float = 0.5
              ) -> dict[str, torch.Tensor]:
    parts = {"bone": bone_loss(joints, reference, frame_mask),
             "angle": angle_loss(joints, limits, frame_mask),
             "sym": symmetry_loss(joints, symmetric, frame_mask)}
    parts["total"] = w_bone * parts["bone"] + w_angle * parts["angle"] + w_sym * parts["sym"]
    return parts


def default_limits(angles: np.ndarray | None = None) -> torch.Tensor:
    """(A, 2) anatomical limits, widened to the 1-99 % percentiles of `angles` (N, A) if given
    (core.kinematics.refine_limits)."""
    arr = kin.limits_array() if angles is None else kin.refine_limits(angles)
    return torch.as_tensor(arr, dtype=torch.float32)


def _masked_mean(err: torch.Tensor, frame_mask: torch.Tensor | None) -> torch.Tensor:
    if frame_mask is None:
        return err.mean()
    m = frame_mask.to(err.dtype)
    return (err * m).sum() / m.sum().clamp_min(1.0)


__all__ = ["bone_lengths", "joint_angles", "reference_bone_lengths", "bone_loss", "angle_loss",
           "symmetry_loss", "symmetry_error", "kals_loss", "default_limits", "palm_frame"]
