"""Training-data augmentation (spec "Data") with the offline KALS quality check.

Operations: time shift of +-2 frames, rotation of +-5 deg about the vertical (Y) axis through
the neck, mirror with left/right swap (core.skeleton.mirror_sagittal), Gaussian noise
N(0, 0.005) on the hand joints. QC (`quality_check`): a sample is dropped when a bone's
length changes by more than 5 % (its per-sequence median, the KALS reference, against the
same sample's before the noise) or more than 10 % of its measured angles violate the limits.
Real signing already
breaks the bare anatomical limits in ~10 % of angle measurements (PHOENIX/DGS samples), so
QC uses limits widened to the training data's 1-99 % percentiles (core.kinematics.refine_limits),
as the spec's KALS does.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..core import kinematics as kin
from ..core.sequence import KeypointSequence
from ..core.skeleton import LEFT_HAND_START, NUM_JOINTS, mirror_confidence, mirror_sagittal

HAND_JOINTS = np.arange(LEFT_HAND_START, NUM_JOINTS)  # both 21-point hands


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    max_shift: int = 2            # frames
    max_rotation_deg: float = 5.0
    mirror_probability: float = 0.5
    hand_noise_std: float = 0.005  # canonical units (shoulder widths)
    bone_tolerance: float = 0.05
    max_angle_violation_fraction: float = 0.10


def time_shift(seq: KeypointSequence, shift: int) -> KeypointSequence:
    """shift > 0 delays the signing by holding the first frame `shift` times; shift < 0 drops
    the first |shift| frames (never all of them)."""
    if shift > 0:
        joints = np.concatenate([np.repeat(seq.joints[:1], shift, 0), seq.joints])
        conf = np.concatenate([np.repeat(seq.confidence[:1], shift, 0), seq.confidence])
        return seq.copy(joints=joints, confidence=conf)
    if shift < 0:
        k = min(-shift, seq.num_frames - 1)
        return seq.slice_frames(k, seq.num_frames)
    return seq.copy()


def rotate_vertical(seq: KeypointSequence, degrees: float) -> KeypointSequence:
    """Rotate about +Y through the origin (the neck) by `degrees`."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=np.float64)
    joints = seq.joints.astype(np.float64) @ rot.T
    joints[~seq.mask] = 0.0
    return seq.copy(joints=joints.astype(np.float32))


def mirror(seq: KeypointSequence) -> KeypointSequence:
    """Left/right swap in the sagittal plane (a right-handed signing becomes left-handed)."""
    meta = dict(seq.meta, mirrored=not seq.meta.get("mirrored", False))
    return seq.copy(joints=mirror_sagittal(seq.joints),
                    confidence=mirror_confidence(seq.confidence), meta=meta)


def hand_noise(seq: KeypointSequence, std: float, rng: np.random.Generator) -> KeypointSequence:
    """Add N(0, std) to the detected hand joints."""
    joints = seq.joints.astype(np.float64).copy()
    noise = rng.normal(0.0, std, size=(seq.num_frames, HAND_JOINTS.size, 3))
    noise[~seq.mask[:, HAND_JOINTS]] = 0.0
    joints[:, HAND_JOINTS] += noise
    return seq.copy(joints=joints.astype(np.float32))


@dataclasses.dataclass(frozen=True)
class QCResult:
    ok: bool
    max_bone_change: float          # largest relative change of a bone's median length
    angle_violation_fraction: float  # share of measured (frame, angle) pairs outside limits
    reason: str


def quality_check(reference: KeypointSequence, augmented: KeypointSequence,
                  limits: np.ndarray | None = None, *, bone_tolerance: float = 0.05,
                  max_angle_violation_fraction: float = 0.10) -> QCResult:
    """Offline KALS QC of one augmented sample against a frame-aligned `reference` (the same
    sample before its noise: shift, rotation and mirror keep every length by construction, so
    what QC measures is what the noise did to the skeleton)."""
    if reference.joints.shape != augmented.joints.shape:
        raise ValueError(f"QC needs frame-aligned sequences, got {reference.joints.shape} "
                         f"and {augmented.joints.shape}")
    ref_src = kin.reference_bone_lengths(reference.joints, reference.mask)
    ref_aug = kin.reference_bone_lengths(augmented.joints, augmented.mask)
    seen = np.isfinite(ref_src) & np.isfinite(ref_aug) & (ref_src > 0)
    change = np.abs(ref_aug[seen] / ref_src[seen] - 1.0)
    max_change = float(change.max()) if change.size else 0.0
    measured = kin.angle_mask(augmented.mask)
    bad = kin.angle_violations(kin.joint_angles(augmented.joints), limits) > 0
    fraction = float((bad & measured).sum() / max(int(measured.sum()), 1))
    reasons = []
    if max_change > bone_tolerance:
        reasons.append(f"bone length changed by {100 * max_change:.1f} % "
                       f"(> {100 * bone_tolerance:.0f} %)")
    if fraction > max_angle_violation_fraction:
        reasons.append(f"{100 * fraction:.1f} % of angles outside limits "
                       f"(> {100 * max_angle_violation_fraction:.0f} %)")
    return QCResult(not reasons, max_change, fraction, "; ".join(reasons) or "ok")


def training_limits(seqs: Sequence[KeypointSequence], percentiles: tuple[float, float] = (1.0, 99.0)
                    ) -> np.ndarray:
    """(A, 2) anatomical limits widened to the data's percentiles (never narrowed)."""
    angles = np.concatenate([kin.joint_angles(s.joints) for s in seqs])
    valid = np.concatenate([kin.angle_mask(s.mask) for s in seqs])
    return kin.refine_limits(angles, valid, percentiles)


def augment_pair(seq: KeypointSequence, rng: np.random.Generator,
                 config: AugmentConfig = AugmentConfig()
                 ) -> tuple[KeypointSequence, KeypointSequence]:
    """One random augmentation (shift, rotation, maybe mirror, then hand noise), returned with
    the same sample before the noise (the frame-aligned QC reference)."""
    shift = int(rng.integers(-config.max_shift, config.max_shift + 1))
    angle = float(rng.uniform(-config.max_rotation_deg, config.max_rotation_deg))
    clean = rotate_vertical(time_shift(seq, shift), angle)
    if rng.random() < config.mirror_probability:
        clean = mirror(clean)
    clean.meta = dict(clean.meta, augmented=True, augment_shift=shift, augment_rotation_deg=angle,
                      parent_id=seq.meta.get("parent_id") or seq.meta.get("id"))
    noisy = hand_noise(clean, config.hand_noise_std, rng) if config.hand_noise_std > 0 else clean
    return noisy, clean


def augment(seq: KeypointSequence, rng: np.random.Generator,
            config: AugmentConfig = AugmentConfig()) -> KeypointSequence:
    """One random augmentation, no QC."""
    return augment_pair(seq, rng, config)[0]


@dataclasses.dataclass
class AugmentReport:
    kept: int = 0
    dropped: int = 0
    reasons: list[str] = dataclasses.field(default_factory=list)


def augment_corpus(seqs: Sequence[KeypointSequence], copies: int = 1, *, seed: int = 0,
                   config: AugmentConfig = AugmentConfig(), limits: np.ndarray | None = None
                   ) -> tuple[list[KeypointSequence], AugmentReport]:
    """`copies` QC-passing augmented samples per sequence (originals not included), with the
    report of what QC dropped. `limits` default: `training_limits(seqs)`."""
    rng = np.random.default_rng(seed)
    limits = training_limits(seqs) if limits is None else limits
    report = AugmentReport()
    out: list[KeypointSequence] = []
    for seq in seqs:
        for _ in range(copies):
            sample, clean = augment_pair(seq, rng, config)
            result = quality_check(clean, sample, limits, bone_tolerance=config.bone_tolerance,
                                   max_angle_violation_fraction=config.max_angle_violation_fraction)
            if result.ok:
                out.append(sample)
                report.kept += 1
            else:
                report.dropped += 1
                report.reasons.append(f"{seq.meta.get('id', '?')}: {result.reason}")
    return out, report
