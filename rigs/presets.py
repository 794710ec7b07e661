"""Bone-map presets (data in rigs/presets/*.json) and automatic preset detection.

A preset maps ROLES (see `ROLES`) to bone names; each role may list alternatives, the first
one present in the rig wins. Preset files (the built-in ones and a user's own folder) are
untrusted input: `load_preset` checks size, types, role names and bone-name lengths and raises
`PresetError` naming the file and the problem.

Detection scores every preset on a rig: the weighted share of the preset's roles found, times
the share of role links the hierarchy agrees with (an upper arm should be an ancestor of its
forearm) and of mapped bones that can really be posed (a bone driven by a copy constraint,
like Rigify's DEF- bones, cannot).
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
from collections import OrderedDict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..core.skeleton import FINGERS, SIDES
from .rig_model import Rig

PRESET_DIR = Path(__file__).resolve().parent / "presets"
MAX_PRESET_BYTES = 256 * 1024
MAX_NAME_CHARS = 63          # Blender's bone name limit
MAX_ALTERNATIVES = 8


class PresetError(ValueError):
    """A preset file is unusable; the message names the file and the problem."""


def _build_roles() -> tuple[str, ...]:
    roles = ["hips", "spine", "chest", "neck", "head"]
    for side in SIDES:
        roles += [f"{side}_shoulder", f"{side}_upper_arm", f"{side}_forearm", f"{side}_hand"]
        for finger in FINGERS:
            roles += [f"{side}_{finger}_{k}" for k in range(5)]
    return tuple(roles)


ROLES: tuple[str, ...] = _build_roles()
ARM_ROLES = tuple(f"{s}_{p}" for s in SIDES for p in ("upper_arm", "forearm", "hand"))
FINGER_ROLES = tuple(r for r in ROLES if any(f"_{f}_" in r for f in FINGERS))


def role_parent(role: str, available: Iterable[str]) -> str | None:
    """The role this one hangs from in a human chain, skipping roles not in `available`
    (e.g. index_1 hangs from index_0 if mapped, else from the hand)."""
    have = set(available)
    chain: list[str]
    m = re.fullmatch(r"(left|right)_(thumb|index|middle|ring|pinky)_(\d)", role)
    if m:
        side, finger, k = m.group(1), m.group(2), int(m.group(3))
        chain = [f"{side}_{finger}_{j}" for j in range(k - 1, -1, -1)] + [f"{side}_hand"]
    else:
        m = re.fullmatch(r"(left|right)_(shoulder|upper_arm|forearm|hand)", role)
        if m:
            order = ["shoulder", "upper_arm", "forearm", "hand"]
            i = order.index(m.group(2))
            chain = [f"{m.group(1)}_{p}" for p in reversed(order[:i])] + ["chest", "spine"]
        else:
            order = ["hips", "spine", "chest", "neck", "head"]
            chain = list(reversed(order[:order.index(role)])) if role in order else []
    return next((r for r in chain if r in have), None)


def _optional(role: str) -> bool:
    return role.endswith("_0") or role.endswith("_4") or role in ("hips", "spine", "chest")


def role_weight(role: str) -> float:
    """How much a role counts in detection: arms most, fingers and head less."""
    if role in ARM_ROLES:
        return 3.0
    if role.endswith("_shoulder") or role in ("neck", "head"):
        return 1.5
    if role.endswith("_0") or role.endswith("_4"):
        return 0.5
    if role in FINGER_ROLES:
        return 1.0
    return 0.5


@dataclasses.dataclass(frozen=True)
class Preset:
    """A validated preset. bone_map: role -> alternatives (first present wins)."""

    name: str
    description: str
    bone_map: dict[str, tuple[str, ...]]
    prefixes: tuple[str, ...] = ("",)
    required: tuple[str, ...] = ()
    set_properties: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    priority: int = 0
    flat: bool = False
    source: str = ""

    def _inferred_prefixes(self, rig: Rig, limit: int = 4,
                           index: "RigIndex | None" = None) -> tuple[str, ...]:
        """Prefixes the rig puts before this preset's names ('Character1_LeftArm',
        'Armature|upperarm_l'), found from the upper-arm bones."""
        found: list[str] = []
        names = self.upper_arm_names()
        # only bones ending with one of the names can give a prefix (one pass, in rig order)
        bones = (index or RigIndex(rig)).ending_with(names)
        for role in ("left_upper_arm", "right_upper_arm"):
            for name in self.bone_map.get(role, ()):
                for bone in bones:
                    if bone != name and bone.endswith(name) and len(bone) - len(name) <= 32:
                        prefix = bone[: len(bone) - len(name)]
                        if prefix not in found and prefix not in self.prefixes:
                            found.append(prefix)
        return tuple(found[:limit])

    def upper_arm_names(self) -> tuple[str, ...]:
        return tuple(n for role in ("left_upper_arm", "right_upper_arm")
                     for n in self.bone_map.get(role, ()))

    def resolve(self, rig: Rig, index: "RigIndex | None" = None) -> tuple[dict[str, str], str]:
        """(role -> bone name found in `rig`, prefix used). The prefix giving most roles wins;
        a bone is never given to two roles; names differing only in case match.
        `index`: the rig's RigIndex when the caller resolves several presets on it."""
        best: tuple[dict[str, str], str] = ({}, "")
        index = index or RigIndex(rig)
        lower = index.lower
        for prefix in self.prefixes + self._inferred_prefixes(rig, index=index):
            mapped: dict[str, str] = {}
            used: set[str] = set()
            for role, names in self.bone_map.items():
                for n in names:
                    full = prefix + n
                    if full not in rig.bones:
                        # 'Hand_L' for 'hand_l': accept a case-only difference if unique.
                        same = lower.get(full.lower(), [])
                        full = same[0] if len(same) == 1 else full
                    if full in rig.bones and full not in used:
                        mapped[role] = full
                        used.add(full)
                        break
            if len(mapped) > len(best[0]):
                best = (mapped, prefix)
        return best


class RigIndex:
    """What detection asks of one rig once per preset, worked out once per detection: bone
    names by lower case, the bones ending with given names, who moves whom. Built for one
    call (the rig does not change during it), never kept."""

    def __init__(self, rig: Rig, names: Iterable[str] = ()) -> None:
        self.rig = rig
        self.lower: dict[str, list[str]] = {}
        for bone in rig.bones:
            self.lower.setdefault(bone.lower(), []).append(bone)
        self._names = tuple(dict.fromkeys(names))
        self._ending = [b for b in rig.bones if b.endswith(self._names)] if self._names else []

    def ending_with(self, names: tuple[str, ...]) -> list[str]:
        """Bones (rig order) that end with one of `names`."""
        if names and set(names) <= set(self._names):
            return [b for b in self._ending if b.endswith(names)]
        return [b for b in self.rig.bones if b.endswith(names)] if names else []

    def moves(self, ancestor: str, bone: str) -> bool:
        """`ancestor in rig.pose_ancestors(bone)`, walking only until it is found (mapped
        parents are usually one or two steps up; a Rigify bone has ~40 pose ancestors)."""
        if ancestor == bone:
            return False
        bones = self.rig.bones
        todo, seen = [bone], {bone}
        while todo:
            b = bones[todo.pop()]
            for n in ((b.parent,) if b.parent else ()) + b.copy_sources + tuple(
                    s for s, _ in b.copy_rotations):
                if n == ancestor:
                    return ancestor in bones
                if n in bones and n not in seen:
                    seen.add(n)
                    todo.append(n)
        return False


@dataclasses.dataclass
class Detection:
    """Result of `detect_preset`: the best preset (None when nothing fits), its score in 0..1,
    role -> bone for the rig, the roles of that preset the rig lacks, a readable message."""

    preset: Preset | None
    score: float
    mapped: dict[str, str]
    unmapped: list[str]
    message: str
    ranking: list[tuple[str, float]] = dataclasses.field(default_factory=list)


def _fail(source: str, problem: str) -> PresetError:
    return PresetError(f"preset {source}: {problem}")


def _check_name(value: Any, source: str, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(source, f"{where} must be a non-empty string, got {value!r:.80}")
    if len(value) > MAX_NAME_CHARS:
        raise _fail(source, f"{where} is longer than {MAX_NAME_CHARS} characters")
    return value


def preset_from_dict(data: Any, source: str = "<dict>") -> Preset:
    """Validate a parsed preset (see rigs/presets/*.json for the schema)."""
    if not isinstance(data, dict):
        raise _fail(source, "the top level must be a JSON object")
    unknown = set(data) - {"name", "description", "match", "bone_map", "set_properties",
                           "priority", "hierarchy"}
    if unknown:
        raise _fail(source, f"unknown keys {sorted(unknown)}")
    name = _check_name(data.get("name"), source, "'name'")
    description = data.get("description", "")
    if not isinstance(description, str) or len(description) > 2000:
        raise _fail(source, "'description' must be a string of at most 2000 characters")
    match = data.get("match", {})
    if not isinstance(match, dict) or set(match) - {"prefix", "required"}:
        raise _fail(source, "'match' must be an object with 'prefix' and/or 'required'")
    prefixes_raw = match.get("prefix", [""])
    if isinstance(prefixes_raw, str):
        prefixes_raw = [prefixes_raw]
    if not isinstance(prefixes_raw, list) or not prefixes_raw or len(prefixes_raw) > MAX_ALTERNATIVES \
            or not all(isinstance(p, str) and len(p) <= MAX_NAME_CHARS for p in prefixes_raw):
        raise _fail(source, "'match.prefix' must be a string or a list of up to "
                            f"{MAX_ALTERNATIVES} strings")
    bone_map_raw = data.get("bone_map")
    if not isinstance(bone_map_raw, dict) or not bone_map_raw:
        raise _fail(source, "'bone_map' must be a non-empty object role -> bone name")
    bone_map: dict[str, tuple[str, ...]] = {}
    for role, names in bone_map_raw.items():
        if role not in ROLES:
            raise _fail(source, f"unknown role {role!r} (roles look like 'left_upper_arm', "
                                "'right_index_2', 'neck')")
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, list) or not names or len(names) > MAX_ALTERNATIVES:
            raise _fail(source, f"role {role!r}: expected a bone name or a list of up to "
                                f"{MAX_ALTERNATIVES} names")
        bone_map[role] = tuple(_check_name(n, source, f"role {role!r}") for n in names)
    required = match.get("required", [])
    if not isinstance(required, list) or not all(isinstance(r, str) for r in required):
        raise _fail(source, "'match.required' must be a list of roles")
    for r in required:
        if r not in bone_map:
            raise _fail(source, f"required role {r!r} is not in 'bone_map'")
    props_raw = data.get("set_properties", {})
    if not isinstance(props_raw, dict) or len(props_raw) > 64:
        raise _fail(source, "'set_properties' must be an object bone -> {property: number}")
    props: dict[str, dict[str, float]] = {}
    for bone, values in props_raw.items():
        _check_name(bone, source, "'set_properties' bone")
        if not isinstance(values, dict) or not all(
                isinstance(k, str) and len(k) <= MAX_NAME_CHARS and isinstance(v, (int, float))
                and not isinstance(v, bool) for k, v in values.items()):
            raise _fail(source, f"'set_properties' of {bone!r} must map names to numbers")
        props[bone] = {k: float(v) for k, v in values.items()}
    priority = data.get("priority", 0)
    if not isinstance(priority, int) or isinstance(priority, bool):
        raise _fail(source, "'priority' must be an integer")
    hierarchy = data.get("hierarchy", "tree")
    if hierarchy not in ("tree", "flat"):
        raise _fail(source, "'hierarchy' must be 'tree' or 'flat'")
    return Preset(name=name, description=description, bone_map=bone_map,
                  prefixes=tuple(prefixes_raw), required=tuple(required), set_properties=props,
                  priority=priority, flat=hierarchy == "flat", source=source)


# Parsed presets by (path, modification time, size): detection runs on every take, and a
# preset file only needs validating again when it changes (Preset is frozen, so sharing is safe).
_PRESET_CACHE: dict[tuple[str, int, int], Preset] = {}


def load_preset(path: str | Path) -> Preset:
    path = Path(path)
    try:
        stat = path.stat()
    except OSError as exc:
        raise PresetError(f"preset {path}: cannot read ({exc.strerror})") from exc
    return _preset_at(os.path.abspath(path), stat)   # no realpath: syscalls


def _preset_at(path: str, stat: os.stat_result) -> Preset:
    """The preset in the file at absolute `path` whose stat is `stat`, parsed once per
    (path, modification time, size)."""
    key = (path, stat.st_mtime_ns, stat.st_size)
    if key not in _PRESET_CACHE:
        _PRESET_CACHE[key] = _parse_preset(Path(path), stat.st_size)
    return _PRESET_CACHE[key]


def _parse_preset(path: Path, size: int) -> Preset:
    if size > MAX_PRESET_BYTES:
        raise PresetError(f"preset {path}: file is {size} bytes, more than {MAX_PRESET_BYTES}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PresetError(f"preset {path}: not valid UTF-8 JSON ({exc})") from exc
    return preset_from_dict(data, str(path))


def load_presets(extra_dirs: Iterable[str | Path] = ()) -> list[Preset]:
    """Built-in presets, then every *.json in `extra_dirs` (a user preset with the name of an
    earlier one replaces it). Raises PresetError on the first bad file."""
    by_name: dict[str, Preset] = {}
    folders = [PRESET_DIR] + [Path(d) for d in extra_dirs]
    for folder in folders:
        for path, stat in _preset_entries(folder):
            preset = _preset_at(path, stat)
            by_name[preset.name] = preset
    return list(by_name.values())


def _preset_entries(folder: Path) -> list[tuple[str, os.stat_result]]:
    """(absolute path, stat) of the folder's *.json files in name order (the files of
    `sorted(folder.glob("*.json"))`), from one os.scandir (pathlib's glob and path objects
    cost more than the listing on every take)."""
    if not folder.is_dir():
        raise PresetError(f"preset folder {folder} does not exist")
    base = os.path.abspath(folder)
    with os.scandir(base) as entries:
        found = sorted((e.name, e) for e in entries if e.name.endswith(".json"))
    out = []
    for name, entry in found:
        path = os.path.join(base, name)
        try:
            out.append((path, entry.stat()))
        except OSError as exc:
            raise PresetError(f"preset {path}: cannot read ({exc.strerror})") from exc
    return out


def _posable(rig: Rig, bone: str) -> bool:
    return not rig.bones[bone].copy_sources


def hand_chirality(rig: Rig, mapped: dict[str, str], side: str) -> float | None:
    """+1 if the mapped `side` hand is built like a right hand, -1 like a left one, None if
    unknown: the thumb lies on the palmar side, and palmar = radial x along for a right hand
    (the convention of core.kinematics.palm_frame)."""
    need = [f"{side}_hand", f"{side}_middle_1", f"{side}_index_1", f"{side}_pinky_1"]
    thumbs = [mapped[r] for r in (f"{side}_thumb_{k}" for k in (4, 3, 2)) if r in mapped]
    if any(r not in mapped for r in need) or not thumbs:
        return None
    head = {r: rig.bones[mapped[r]].head for r in need}
    wrist = head[need[0]]
    along = head[need[1]] - wrist
    along = along / max(float(np.linalg.norm(along)), 1e-9)
    across = head[need[2]] - head[need[3]]
    radial = across - across.dot(along) * along
    palmar_right = np.cross(radial, along)
    thumb = rig.effective_end(thumbs[0]) - wrist
    value = float(np.dot(palmar_right, thumb))
    return None if abs(value) < 1e-12 else float(np.sign(value))


def score_preset(preset: Preset, rig: Rig, index: RigIndex | None = None
                 ) -> tuple[float, dict[str, str]]:
    """(score in 0..1, role -> bone) of one preset on one rig (`index`: its RigIndex, shared
    by the presets of one detection)."""
    index = index or RigIndex(rig, preset.upper_arm_names())
    mapped, prefix = preset.resolve(rig, index)
    if any(r not in mapped for r in preset.required) or not mapped:
        return 0.0, mapped
    # Optional roles (metacarpals, tips, torso) count when present, never against a preset.
    total = sum(role_weight(r) for r in preset.bone_map if not _optional(r) or r in mapped)
    coverage = sum(role_weight(r) for r in mapped) / total
    guessed = 1.0 if prefix in preset.prefixes else 0.99   # an inferred prefix is a guess
    links = agree = 0
    if not preset.flat:
        for role, bone in mapped.items():
            parent_role = role_parent(role, mapped)
            if parent_role is None:
                continue
            links += 1
            agree += index.moves(mapped[parent_role], bone)
    consistency = agree / links if links else 1.0
    posable = sum(_posable(rig, b) for b in mapped.values()) / len(mapped)
    handed = 1.0
    if not any(r in mapped for r in ("left_upper_arm", "right_upper_arm")):
        # A hand-only rig: its side comes from its shape, not its (shared) bone names.
        for side, sign in (("left", -1.0), ("right", 1.0)):
            chirality = hand_chirality(rig, mapped, side)
            if chirality is not None and chirality != sign:
                handed = 0.5
    return coverage * consistency * posable * handed * guessed, mapped


def _summary(mapped: dict[str, str]) -> str:
    parts = []
    body = [r for r in ("neck", "head") if r in mapped]
    for side in SIDES:
        arm = [p for p in ("shoulder", "upper_arm", "forearm", "hand") if f"{side}_{p}" in mapped]
        fingers = {f: sum(f"{side}_{f}_{k}" in mapped for k in range(1, 5)) for f in FINGERS}
        meta = sum(f"{side}_{f}_0" in mapped for f in FINGERS)
        finger_text = ("no fingers" if not any(fingers.values()) else
                       "fingers " + "/".join(str(fingers[f]) for f in FINGERS) + " bones"
                       + (f", {meta} metacarpals" if meta else ""))
        parts.append(f"{side}: {'+'.join(arm) if arm else 'no arm'}, {finger_text}")
    return "; ".join(([", ".join(body)] if body else ["no neck/head"]) + parts)


# Detections by (rig name, rig content, the presets themselves, min_score): a Sign press reads
# the same character again and again. The key holds the preset objects (compared by
# identity), so a changed preset file (a new Preset from load_preset) is a new key too.
_DETECTIONS: "OrderedDict[tuple, tuple[tuple[Preset, ...], Detection]]" = OrderedDict()
_MAX_DETECTIONS = 8


def detect_preset(rig: Rig, presets: list[Preset] | None = None,
                  min_score: float = 0.3) -> Detection:
    """Score every preset on `rig` and return the best, with how sure and what is missing.
    (Kept per rig content and preset list: the same rig detects to the same result.)"""
    presets = load_presets() if presets is None else presets
    key = (rig.name, rig.fingerprint(), tuple(id(p) for p in presets), float(min_score))
    kept = _DETECTIONS.get(key)
    if kept is not None and len(kept[0]) == len(presets) and all(
            a is b for a, b in zip(kept[0], presets)):
        _DETECTIONS.move_to_end(key)
        return _copy_detection(kept[1])
    detection = _detect(rig, presets, min_score)
    _DETECTIONS[key] = (tuple(presets), _copy_detection(detection))
    while len(_DETECTIONS) > _MAX_DETECTIONS:
        _DETECTIONS.popitem(last=False)
    return detection


def _copy_detection(d: Detection) -> Detection:
    """A copy the caller may change (the preset itself is frozen and shared)."""
    return dataclasses.replace(d, mapped=dict(d.mapped), unmapped=list(d.unmapped),
                               ranking=list(d.ranking))


def _detect(rig: Rig, presets: list[Preset], min_score: float) -> Detection:
    index = RigIndex(rig, (n for p in presets for n in p.upper_arm_names()))
    scored = []
    for p in presets:
        s, m = score_preset(p, rig, index)
        scored.append((s, len(m), p.priority, p, m))
    # Equal scores: the preset mapping more roles, then the higher priority.
    scored.sort(key=lambda x: (round(x[0], 6), x[1], x[2]), reverse=True)
    ranking = [(p.name, round(s, 3)) for s, _, _, p, _ in scored]
    best_score, _, _, best, mapped = scored[0] if scored else (0.0, 0, 0, None, {})
    if best is None or best_score < min_score:
        near = scored[0][3] if scored else None
        found = scored[0][4] if scored else {}
        roles = list(near.required) + [r for r in near.bone_map if r not in near.required
                                       and not _optional(r)] if near else list(ARM_ROLES)
        missing = [r for r in roles if r not in found]
        closest = (f"closest {near.name!r}, {len(found)} roles found" if found else
                   f"none of the {len(scored)} presets knows its bone names")
        message = (f"rig {rig.name!r}: no preset fits ({closest}). Could not map: "
                   f"{', '.join(missing[:24])}{' ...' if len(missing) > 24 else ''}. "
                   "Make a preset JSON for this rig (see docs/retargeting.md).")
        return Detection(None, float(best_score), {}, missing, message, ranking)
    unmapped = [r for r in best.bone_map if r not in mapped]
    # The runner-up that would animate different bones (a preset mapping the same bones is
    # no doubt about the result).
    def animated(m: dict[str, str]) -> set[tuple[str, str]]:
        return {(r, b) for r, b in m.items() if r not in ("hips", "spine", "chest")}

    others = [x for x in scored[1:] if animated(x[4]) != animated(mapped)]
    second = others[0][0] if others else 0.0
    second_name = others[0][3].name if others else "-"
    sure = "sure" if best_score >= 0.8 and best_score - second >= 0.1 else (
        "fairly sure" if best_score >= 0.5 else "unsure")
    message = (f"rig {rig.name!r}: preset {best.name!r}, score {best_score:.2f} ({sure}; next "
               f"{second_name} {second:.2f}); "
               f"{len(mapped)} roles mapped: {_summary(mapped)}")
    if not any(r in mapped for r in FINGER_ROLES):
        message += ". No finger bones: body only, hand shapes are not animated"
    if not any(r in mapped for r in ("left_upper_arm", "right_upper_arm")):
        message += ". No arm bones: hands only"
    return Detection(best, float(best_score), mapped, unmapped, message, ranking)
