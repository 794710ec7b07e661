"""The KALS check: per-frame, per-joint kinematic violations of a skeleton sequence.

One implementation, used on generated and imported sequences, on the baked rig (through its
joint positions) and by the evaluation's KVR. The rules and their sizes:

    bone_length  a bone's length is off its reference (per-sequence median) by more than
                 `bone_tolerance` (relative); peak = largest relative error
    joint_angle  an angle of core.kinematics.ANGLE_NAMES is outside its limits; peak = degrees
    symmetry     (only on frames where a two-handed symmetric sign is signed: the method's
                 per-frame indicator 1_sym(t), see `symmetric_frames`) a right-side arm/hand
                 joint is farther than `symmetry_tolerance` (shoulder widths) from the
                 reflection of its left partner; peak = that distance
    torso        a hand joint is inside the torso box deeper than `torso_margin`; peak = depth

KVR (kinematic validity rate) counts the frames whose every bone and every angle is valid, as the
thesis defines it (symmetry and torso are reported but do not enter KVR), over the frames where
at least one bone or angle is measured: a frame without any detected bone (a detector that lost
the signer) is no evidence of validity and is left out (`KalsResult.frame_measured`).
"""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from . import kinematics as kin
from .skeleton import (ARM_JOINTS, BONE_NAMES, BONES, JOINT_NAMES, LEFT_HAND, L_SHOULDER,
                       NUM_JOINTS, RIGHT_HAND, R_SHOULDER)

RULES: tuple[str, ...] = ("bone_length", "joint_angle", "symmetry", "torso")


@dataclasses.dataclass
class KalsThresholds:
    """Tolerances of the rules. `limits` None = the calibrated limits (anatomical ranges widened
    to the training percentiles, as the thesis refines them); `anatomical()` gives the strict
    textbook ranges."""
    bone_tolerance: float = 0.05
    limits: np.ndarray | None = None  # (A, 2) degrees
    symmetry_tolerance: float = 0.25  # shoulder widths
    torso_margin: float | None = 0.05  # shoulder widths; None switches the torso rule off

    @classmethod
    def anatomical(cls, **changes: object) -> "KalsThresholds":
        return cls(limits=kin.limits_array(), **changes)  # type: ignore[arg-type]

    def angle_limits(self) -> np.ndarray:
        return calibrated_limits() if self.limits is None else np.asarray(self.limits, float)


# The default tolerances, defined once (the fields above): the take options, the panel's
# properties and the rig-layer check read them from here.
DEFAULT_THRESHOLDS = KalsThresholds()


@dataclasses.dataclass(frozen=True)
class ViolationSpan:
    rule: str
    joint: str
    detail: str
    start: int
    end: int  # inclusive
    peak: float

    @property
    def num_frames(self) -> int:
        return self.end - self.start + 1

    def to_dict(self) -> dict:
        return {"rule": self.rule, "joint": self.joint, "detail": self.detail,
                "start": self.start, "end": self.end, "frames": self.num_frames,
                "peak": round(float(self.peak), 6)}


@dataclasses.dataclass
class KalsResult:
    bone_error: np.ndarray      # (T, B) relative length error, NaN where unmeasured
    angle_excess: np.ndarray    # (T, A) degrees outside the limits, 0 inside or unmeasured
    symmetry_error: np.ndarray  # (T, 50) distance to the mirrored partner (0 when not checked)
    torso_depth: np.ndarray     # (T, 50) depth inside the torso box (<= 0 outside)
    frame_valid: np.ndarray     # (T,) every bone and angle valid (the KVR rule)
    joint_flags: np.ndarray     # (T, 50) the joint breaks some rule on that frame
    spans: list[ViolationSpan]
    frame_measured: np.ndarray | None = None   # (T,) some bone or angle measured (None: all)

    @property
    def kvr(self) -> float:
        """Share of the measured frames that are valid (1.0 when no frame is measured)."""
        valid = self.frame_valid if self.frame_measured is None else \
            self.frame_valid[self.frame_measured]
        return float(valid.mean()) if valid.size else 1.0

    def rule_flags(self, rule: str) -> np.ndarray:
        """(T, 50) where `rule` flags each joint."""
        flags = np.zeros_like(self.joint_flags)
        for span in self.spans:
            if span.rule == rule:
                flags[span.start:span.end + 1, JOINT_NAMES.index(span.joint)] = True
        return flags


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) of every run of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags.astype(bool), [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def _spans(rule: str, flags: np.ndarray, size: np.ndarray, joints: np.ndarray,
           details: tuple[str, ...]) -> list[ViolationSpan]:
    spans = []
    for column in range(flags.shape[1]):
        for start, end in _runs(flags[:, column]):
            spans.append(ViolationSpan(rule, JOINT_NAMES[int(joints[column])], details[column],
                                       start, end, float(np.nanmax(size[start:end + 1, column]))))
    return spans


_SYMMETRY_JOINTS = np.array(list(ARM_JOINTS["right"]) + list(range(RIGHT_HAND.start, RIGHT_HAND.stop)))
_HAND_JOINTS = np.array(list(range(LEFT_HAND.start, LEFT_HAND.stop))
                        + list(range(RIGHT_HAND.start, RIGHT_HAND.stop)))


def torso_depth(joints: np.ndarray) -> np.ndarray:
    """(T, 50) how deep each joint is inside a torso box (positive inside, shoulder widths).

    The box spans the shoulders in x (less 10 %), from 0.15 to 1.5 below the shoulder line in y,
    and from 0.35 behind to 0.15 in front of the shoulder line in z: a chest ~0.5 shoulder widths
    deep, as in adult anthropometry (chest depth / biacromial width ~0.55), kept a little
    shallow in front because monocular depth of hands near the chest is unreliable.
    """
    joints = np.asarray(joints, dtype=np.float64)
    return torso_depth_of(joints, joints[:, L_SHOULDER], joints[:, R_SHOULDER])


def torso_depth_of(points: np.ndarray, left_shoulder: np.ndarray,
                   right_shoulder: np.ndarray) -> np.ndarray:
    """`torso_depth` of any (..., T, N, 3) points against the box of (T, 3) shoulders."""
    left, right = np.asarray(left_shoulder, np.float64), np.asarray(right_shoulder, np.float64)
    half = (0.45 * np.abs(left[:, 0] - right[:, 0]))[:, None]
    centre_x = (0.5 * (left[:, 0] + right[:, 0]))[:, None]
    top = (0.5 * (left[:, 1] + right[:, 1]) - 0.15)[:, None]
    mid_z = (0.5 * (left[:, 2] + right[:, 2]))[:, None]
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    dx = half - np.abs(x - centre_x)
    dy = np.minimum(top - y, y - (top - 1.35))
    dz = np.minimum(mid_z + 0.15 - z, z - (mid_z - 0.35))
    return np.minimum(np.minimum(dx, dy), dz)


def check(joints: np.ndarray, mask: np.ndarray | None = None,
          reference_lengths: np.ndarray | None = None,
          thresholds: KalsThresholds | None = None,
          symmetric: bool | np.ndarray = False) -> KalsResult:
    """Run every KALS rule on (T, 50, 3) canonical joints (mask (T, 50): detected joints).

    symmetric: the per-frame indicator 1_sym(t) as a (T,) bool array (`symmetric_frames`), or
    one bool for every frame (True = the whole take is one symmetric sign)."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"expected joints of shape (T, 50, 3), got {joints.shape}")
    frames = joints.shape[0]
    thresholds = thresholds or KalsThresholds()
    mask = np.ones((frames, NUM_JOINTS), bool) if mask is None else np.asarray(mask, bool)
    reference = (kin.reference_bone_lengths(joints, mask) if reference_lengths is None
                 else np.asarray(reference_lengths, dtype=np.float64))

    seen_bones = kin.bone_mask(mask) & np.isfinite(reference)[None] & (reference > 0)[None]
    with np.errstate(invalid="ignore", divide="ignore"):
        bone_error = np.where(seen_bones, kin.bone_lengths(joints) / reference[None] - 1.0, np.nan)
    bone_bad = seen_bones & (np.abs(np.nan_to_num(bone_error)) > thresholds.bone_tolerance)

    seen_angles = kin.angle_mask(mask)
    angle_excess = np.where(seen_angles,
                            kin.angle_violations(kin.joint_angles(joints), thresholds.angle_limits()),
                            0.0)
    angle_bad = angle_excess > 0

    if np.ndim(symmetric) and np.shape(symmetric) != (frames,):
        raise ValueError(f"symmetric needs one flag per frame ({frames}), got {np.shape(symmetric)}")
    gate = np.broadcast_to(np.asarray(symmetric, dtype=bool), (frames,))
    symmetry = np.zeros((frames, NUM_JOINTS))
    symmetry_bad = np.zeros((frames, _SYMMETRY_JOINTS.size), bool)
    if gate.any():
        symmetry = kin.symmetry_error(joints)
        partner_seen = mask & mask[:, kin.MIRROR_INDEX] & gate[:, None]
        symmetry = np.where(partner_seen, symmetry, 0.0)
        symmetry_bad = symmetry[:, _SYMMETRY_JOINTS] > thresholds.symmetry_tolerance

    depth = torso_depth(joints)
    torso_bad = np.zeros((frames, _HAND_JOINTS.size), bool)
    if thresholds.torso_margin is not None:
        torso_bad = (depth[:, _HAND_JOINTS] > thresholds.torso_margin) & mask[:, _HAND_JOINTS]

    bone_children = np.array([c for _, c in BONES])
    spans = (_spans("bone_length", bone_bad, np.abs(np.nan_to_num(bone_error)), bone_children,
                    BONE_NAMES)
             + _spans("joint_angle", angle_bad, angle_excess, kin.ANGLE_JOINTS, kin.ANGLE_NAMES)
             + _spans("symmetry", symmetry_bad, symmetry[:, _SYMMETRY_JOINTS], _SYMMETRY_JOINTS,
                      tuple(f"mirror of {JOINT_NAMES[kin.MIRROR_INDEX[j]]}" for j in _SYMMETRY_JOINTS))
             + _spans("torso", torso_bad, depth[:, _HAND_JOINTS], _HAND_JOINTS,
                      tuple("inside torso" for _ in _HAND_JOINTS)))
    spans.sort(key=lambda s: (s.start, s.rule, s.joint))

    joint_flags = np.zeros((frames, NUM_JOINTS), bool)
    np.logical_or.at(joint_flags, (slice(None), bone_children), bone_bad)
    np.logical_or.at(joint_flags, (slice(None), kin.ANGLE_JOINTS), angle_bad)
    np.logical_or.at(joint_flags, (slice(None), _SYMMETRY_JOINTS), symmetry_bad)
    np.logical_or.at(joint_flags, (slice(None), _HAND_JOINTS), torso_bad)

    frame_valid = ~(bone_bad.any(axis=1) | angle_bad.any(axis=1))
    measured = seen_bones.any(axis=1) | seen_angles.any(axis=1)
    return KalsResult(bone_error, angle_excess, symmetry, depth, frame_valid, joint_flags, spans,
                      measured)


def kvr(joints: np.ndarray, mask: np.ndarray | None = None,
        reference_lengths: np.ndarray | None = None,
        thresholds: KalsThresholds | None = None) -> float:
    """Kinematic validity rate: share of the measured frames with every bone and angle valid."""
    return check(joints, mask, reference_lengths, thresholds).kvr


def spans_to_json(spans: list[ViolationSpan]) -> list[dict]:
    return [span.to_dict() for span in spans]


def write_report(result: KalsResult, path: str | Path, **extra: object) -> None:
    """JSON report with every span, the KVR and whatever context `extra` adds (source, rig...)."""
    measured = result.frame_valid.size if result.frame_measured is None else \
        int(result.frame_measured.sum())
    payload = {"kvr": result.kvr, "num_frames": int(result.frame_valid.size),
               "num_frames_measured": int(measured),
               "num_spans": len(result.spans), "spans": spans_to_json(result.spans), **extra}
    Path(path).write_text(json.dumps(payload, indent=2, ensure_ascii=False), encoding="utf-8")


_SYMMETRIC_WORDS_FILE = Path(__file__).with_name("symmetric_signs.json")


def _symmetric_words() -> frozenset[str]:
    data = json.loads(_SYMMETRIC_WORDS_FILE.read_text(encoding="utf-8"))
    return frozenset(w.lower() for words in data["words"].values() for w in words)


def is_symmetric_text(text: str, gloss: str = "") -> bool:
    """True when text or gloss names a sign that is usually made with both hands mirrored.

    A word-list heuristic (core/symmetric_signs.json): the thesis gates L_sym by such text, and
    the list is data a user can extend.
    """
    tokens = re.findall(r"\w+", f"{text} {gloss}".lower())
    words = _symmetric_words()
    return any(token in words for token in tokens)


def symmetric_frames(text: str, num_frames: int, gloss: str = "",
                     timings: Sequence[tuple[str, float, float]] | None = None,
                     fps: float = 25.0) -> np.ndarray:
    """(T,) the per-frame indicator 1_sym(t) of the method's L_sym: True on the frames where
    a listed two-handed symmetric sign is signed.

    timings: (word or gloss, start_s, end_s) relative to the first frame (DGS gloss timings,
    a plan's items): exact. Without timings the signs (the glosses when given, else the
    words of the text) are spread evenly over the frames in their order, so a symmetric word
    marks only its share of the sentence instead of the whole sentence.
    """
    flags = np.zeros(max(int(num_frames), 0), dtype=bool)
    if flags.size == 0:
        return flags
    words = _symmetric_words()
    if timings:
        for word, start, end in timings:
            if any(t in words for t in re.findall(r"\w+", str(word).lower())):
                a = max(int(np.floor(start * fps)), 0)
                b = min(int(np.ceil(end * fps)), flags.size)
                flags[a:b] = True
        return flags
    tokens = re.findall(r"\w+", (gloss if gloss.strip() else text).lower())
    n = len(tokens)
    for k, token in enumerate(tokens):
        if token in words:
            flags[int(np.floor(k * flags.size / n)):int(np.ceil((k + 1) * flags.size / n))] = True
    return flags


_CALIBRATED_LIMITS_FILE = Path(__file__).with_name("kals_limits.json")


def calibrated_limits() -> np.ndarray:
    """(A, 2) anatomical limits widened to the 1-99 % percentiles of the training split.

    Written by `scripts/calibrate_kals.py` (the thesis refines anatomical limits with training
    percentiles). Falls back to the anatomical limits when the file is absent. Read once.
    """
    global _calibrated_cache
    if _calibrated_cache is None:
        limits = kin.limits_array()
        if _CALIBRATED_LIMITS_FILE.is_file():
            data = json.loads(_CALIBRATED_LIMITS_FILE.read_text(encoding="utf-8"))
            by_name = {row["angle"]: (row["low"], row["high"]) for row in data["limits"]}
            limits = np.array([by_name.get(name, tuple(row)) for name, row
                               in zip(kin.ANGLE_NAMES, limits)], dtype=np.float64)
        _calibrated_cache = limits
    return _calibrated_cache.copy()


_calibrated_cache: np.ndarray | None = None
