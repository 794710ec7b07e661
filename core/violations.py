"""KALS spans an animator can act on: merged per (layer, rule, bone), with a severity.

`core.kals.check` gives one span per joint and rule run; on a real take that is ~100 spans,
most of them the fingers of one hand dipping into the torso for the same few frames. This
module folds them into rows to fix:

* group: (layer, rule, bone). A joint belongs to the bone `bone_for_joint` gives it (joints
  without a bone keep their own name). The torso rule groups by the HAND: it is the hand's
  position that is wrong, and the fingers inside the torso are listed as detail.
* merge: spans of one group that overlap, touch or are at most `max_gap` keypoint frames apart
  become one violation (a flicker on/off is one problem).
* severity: how far past the limit the worst frame went, in the rule's unit (SEVERITY_UNITS):
  bone_length  % of the bone's reference length past the tolerance
  joint_angle  degrees outside the angle's limits
  symmetry     shoulder widths past the symmetry tolerance
  torso        shoulder widths deeper than the torso margin
* score: severity divided by the rule's STEP (what counts as "one unit of bad" for that rule),
  so rows of different rules can be sorted in one list; `merge` returns them sorted by it.

Pure: no bpy. The Blender side (violations list, JSON reports) calls `merge` and `summarize`.
"""
from __future__ import annotations

import dataclasses
from typing import Iterable, Mapping

from .kals import KalsThresholds

DEFAULT_MAX_GAP = 3  # keypoint frames (0.12 s at 25 fps): a flicker, not a new problem

SEVERITY_UNITS: dict[str, str] = {"bone_length": "%", "joint_angle": "°", "symmetry": "SW",
                                  "torso": "SW"}
UNIT_NAMES: dict[str, str] = {"%": "% of the bone length", "°": "degrees",
                              "SW": "shoulder widths"}
# One "step" of badness per rule, for sorting rows of different rules together: the bone
# tolerance itself (5 %), 10 degrees of angle, the symmetry tolerance, ~2 cm of torso depth.
STEP: dict[str, float] = {"bone_length": 5.0, "joint_angle": 10.0, "symmetry": 0.25,
                          "torso": 0.05}
RULE_LABELS: dict[str, str] = {"bone_length": "Bone length", "joint_angle": "Joint angle",
                               "symmetry": "Symmetry", "torso": "Torso"}
RULE_SHORT: dict[str, str] = {"bone_length": "length", "joint_angle": "angle",
                              "symmetry": "mirror", "torso": "torso"}


@dataclasses.dataclass(frozen=True)
class Violation:
    """One row to act on: a rule broken by one bone on one layer over frames [start, end]."""

    layer: str
    rule: str
    group: str               # the joint naming the row (the hand's root joint for torso)
    bone: str                # rig bone ("" when the joint has none)
    label: str               # short readable name of the bone ("L index 2", "L hand")
    start: int               # keypoint frames, inclusive
    end: int
    flagged_frames: int      # frames inside [start, end] some merged span flags
    peak: float              # the largest raw KALS size (core.kals units)
    severity: float          # past the limit, in `unit`
    unit: str
    score: float             # severity / STEP[rule]
    joints: tuple[str, ...]  # every joint that took part
    details: tuple[str, ...]  # every bone / angle / "inside torso" detail
    worst_joint: str
    worst_detail: str
    worst_frame_start: int   # the span holding the peak
    num_spans: int

    @property
    def num_frames(self) -> int:
        return self.end - self.start + 1

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out.update(joints=list(self.joints), details=list(self.details),
                   peak=round(self.peak, 6), severity=round(self.severity, 4),
                   score=round(self.score, 4), frames=self.num_frames)
        return out


def severity(rule: str, peak: float, thresholds: KalsThresholds | None = None) -> float:
    """How far `peak` (core.kals' span size) is past the rule's limit, in SEVERITY_UNITS."""
    t = thresholds or KalsThresholds()
    if rule == "bone_length":
        return max(abs(peak) - t.bone_tolerance, 0.0) * 100.0
    if rule == "joint_angle":
        return max(peak, 0.0)  # already degrees outside the limits
    if rule == "symmetry":
        return max(peak - t.symmetry_tolerance, 0.0)
    if rule == "torso":
        return max(peak - (t.torso_margin or 0.0), 0.0)
    raise ValueError(f"unknown KALS rule {rule!r}")


def group_joint(rule: str, joint: str) -> str:
    """The joint a span is filed under: the hand's root for torso spans of hand joints."""
    if rule == "torso":
        for side in ("left", "right"):
            if joint.startswith(f"{side}_hand_"):
                return f"{side}_hand_wrist"
    return joint


def short_name(name: str) -> str:
    """'left_index_2' / 'left_hand_index_pip' -> 'L index 2' / 'L index pip';
    'left_hand_wrist' -> 'L hand'; 'right_upper_arm' -> 'R arm'."""
    for side, letter in (("left_", "L "), ("right_", "R ")):
        if name.startswith(side):
            rest = name[len(side):]
            if rest in ("hand_wrist", "hand"):
                rest = "hand"
            elif rest.startswith("hand_"):
                rest = rest[len("hand_"):]
            elif rest == "upper_arm":
                rest = "arm"  # "L upper arm" does not fit a default-width sidebar row
            return letter + rest.replace("_", " ")
    return name.replace("_", " ")


def _label(group: str, bone: str, role_for_bone: Mapping[str, str]) -> str:
    role = role_for_bone.get(bone) if bone else None
    return short_name(role or group)


def merge(spans: Iterable, bone_for_joint: Mapping[str, str] | None = None,
          thresholds: KalsThresholds | None = None, *, max_gap: int = DEFAULT_MAX_GAP,
          role_for_bone: Mapping[str, str] | None = None) -> list[Violation]:
    """Fold KALS spans (anything with rule, joint, detail, start, end, peak and optionally
    layer) into Violations, sorted by score (worst first), then length, then start."""
    if max_gap < 0:
        raise ValueError(f"max_gap must be >= 0, got {max_gap}")
    bones = bone_for_joint or {}
    roles = role_for_bone or {}
    groups: dict[tuple[str, str, str], list] = {}
    for span in spans:
        group = group_joint(span.rule, span.joint)
        bone = bones.get(group, "")
        key = (getattr(span, "layer", ""), span.rule, bone or group)
        groups.setdefault(key, []).append((group, bone, span))
    rows: list[Violation] = []
    for (layer, rule, _), members in groups.items():
        members.sort(key=lambda m: (m[2].start, m[2].end))
        run: list = []
        for member in members:
            if run and member[2].start > max(m[2].end for m in run) + 1 + max_gap:
                rows.append(_row(layer, rule, run, thresholds, roles))
                run = []
            run.append(member)
        rows.append(_row(layer, rule, run, thresholds, roles))
    rows.sort(key=lambda r: (-r.score, -r.num_frames, r.start, r.layer, r.rule, r.label))
    return rows


def _row(layer: str, rule: str, run: list, thresholds: KalsThresholds | None,
         roles: Mapping[str, str]) -> Violation:
    group, bone, _ = run[0]
    spans = [m[2] for m in run]
    worst = max(spans, key=lambda s: abs(s.peak))
    flagged: set[int] = set()
    for s in spans:
        flagged.update(range(s.start, s.end + 1))
    sev = severity(rule, float(worst.peak), thresholds)
    return Violation(
        layer=layer, rule=rule, group=group, bone=bone, label=_label(group, bone, roles),
        start=min(s.start for s in spans), end=max(s.end for s in spans),
        flagged_frames=len(flagged), peak=float(worst.peak), severity=sev,
        unit=SEVERITY_UNITS[rule], score=sev / STEP[rule],
        joints=tuple(dict.fromkeys(s.joint for s in spans)),
        details=tuple(dict.fromkeys(s.detail for s in spans)),
        worst_joint=worst.joint, worst_detail=worst.detail,
        worst_frame_start=worst.start, num_spans=len(spans))


def format_severity(value: float, unit: str) -> str:
    """'12.3°', '4.1 %', '0.13 SW'."""
    if unit == "°":
        return f"{value:.1f}°"
    if unit == "%":
        return f"{value:.1f} %"
    return f"{value:.2f} {unit}"


def format_frames(start: int, end: int) -> str:
    return f"{start}" if start == end else f"{start}-{end}"


def describe(v: Violation, frame_start: int | None = None, frame_end: int | None = None) -> str:
    """Everything about a row in words (the tooltip and the JSON's `text`); frames are the
    given scene frames, else the keypoint frames."""
    first = v.start if frame_start is None else frame_start
    last = v.end if frame_end is None else frame_end
    joints = ", ".join(short_name(j) for j in v.joints)
    where = (f"{short_name(v.worst_joint)} deepest" if v.rule == "torso"
             else f"{v.worst_detail.replace('_', ' ')} at {short_name(v.worst_joint)}")
    return (f"{RULE_LABELS[v.rule]} on the {v.layer or 'source'} layer, bone "
            f"{v.bone or '(none)'} ({v.label}), frames {format_frames(first, last)}: "
            f"{format_severity(v.severity, v.unit)} past the limit "
            f"({UNIT_NAMES[v.unit]}), {where}; {v.num_spans} span(s) of {joints}")


def scene_frames(start: int, end: int, start_frame: int, frame_scale: float) -> tuple[int, int]:
    """Keypoint frames [start, end] -> scene frames (frame_scale = scene fps / clip fps), as the
    violations list and the JSON reports give them."""
    return (start_frame + int(round(start * frame_scale)),
            start_frame + int(round(end * frame_scale)))


def records(rows: Iterable[Violation], start_frame: int = 0, frame_scale: float = 1.0
            ) -> list[dict]:
    """JSON-ready rows: every field, the scene frames and the row in words."""
    out = []
    for row in rows:
        first, last = scene_frames(row.start, row.end, start_frame, frame_scale)
        entry = row.to_dict()
        entry.update(scene_frame_start=first, scene_frame_end=last,
                     text=describe(row, first, last))
        out.append(entry)
    return out


@dataclasses.dataclass(frozen=True)
class RuleSummary:
    rule: str
    count: int
    worst: float   # largest severity, in `unit`
    unit: str
    frames: int    # keypoint frames flagged by the rule on any bone (union)

    def to_dict(self) -> dict:
        return {"rule": self.rule, "rows": self.count, "worst": round(self.worst, 4),
                "unit": self.unit, "frames": self.frames, "text": self.text()}

    def parts(self) -> tuple[str, str]:
        """('torso 9', 'max 0.14 SW'): the two halves of the panel's summary row."""
        worst = format_severity(self.worst, self.unit)
        return f"{RULE_SHORT[self.rule]} {self.count}", f"max {worst}"

    def text(self) -> str:
        return ", ".join(self.parts())


def summarize(rows: Iterable[Violation]) -> list[RuleSummary]:
    """Per-rule count, worst severity and flagged frames, worst rule (by score) first."""
    by_rule: dict[str, list[Violation]] = {}
    for row in rows:
        by_rule.setdefault(row.rule, []).append(row)
    out = []
    for rule, items in by_rule.items():
        frames: set[int] = set()
        for r in items:
            frames.update(range(r.start, r.end + 1))
        out.append(RuleSummary(rule, len(items), max(r.severity for r in items),
                               SEVERITY_UNITS[rule], len(frames)))
    out.sort(key=lambda s: -s.worst / STEP[s.rule])
    return out
