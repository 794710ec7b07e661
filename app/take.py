"""One take, the steps every SignGen entry point shares (panel operators and the batch script):
find and check the target rig, retarget, bake, check KALS on the source keypoints and on the
baked rig (app.blender.kals_layers), highlight the violations. Keypoints come from
app.keypoints.

UI-free: nothing here reads or writes the add-on's scene properties (`scene.signgen`); the
take is returned as a `TakeResult` and the operators show it (operators.common.show_take).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import bpy
import numpy as np

from ..core import kals, roles, violations
from ..core.sequence import KeypointSequence
from ..core.violations import Violation
from ..rigs.presets import PresetError, detect_preset, load_presets
from ..rigs.rig_model import RigError
from ..rigs.gaps import untracked_spans
from ..rigs.solver import ARM_MODES, RetargetOptions, retarget
from .blender import actions as act
from .blender import kals_layers
from .blender.rig_measures import rig_nose
from .blender.bake import SIGNGEN_TRACK_PREFIX, BakeError, bake_result, check_bakeable
from .blender.blender_rig import rig_from_armature
from .blender.highlight import apply_highlights, clear_highlights
from .errors import SignGenError


# ---------------------------------------------------------------------------- options

@dataclasses.dataclass
class TakeOptions:
    """What a take needs besides the keypoints and the rig (the panel's Options, or batch args;
    operators.common.take_options reads them from the panel)."""

    start_frame: int = 1
    fps_mode: str = 'KEEP'          # 'KEEP' scene fps (retime) | 'SET' scene fps to the clip's
    output_mode: str = 'ACTION'     # 'ACTION' new active action | 'NLA' new NLA strip
    set_frame_range: bool = True
    preset: str = "AUTO"
    default_preset: str = "AUTO"
    bone_tolerance: float = kals.DEFAULT_THRESHOLDS.bone_tolerance
    symmetry_tolerance: float = kals.DEFAULT_THRESHOLDS.symmetry_tolerance
    torso_margin: float = kals.DEFAULT_THRESHOLDS.torso_margin
    symmetry_check: str = 'AUTO'    # 'AUTO' | 'ON' | 'OFF'
    kals_limits: str = 'CALIBRATED'  # 'CALIBRATED' (training percentiles) | 'ANATOMICAL'
    arm_mode: str = 'PLACE'         # 'PLACE' | 'DIRECTION' | 'REACH' (rigs.solver.ARM_MODES)
    highlight: bool = True
    highlight_spheres: bool = False  # red spheres on violating bones (visible in renders)


@dataclasses.dataclass
class RigMatch:
    rig: Any                        # rigs.rig_model.Rig
    bone_map: dict[str, str]        # role -> bone name of this armature
    preset_name: str
    detected_name: str              # what detection found (may differ from preset_name)
    message: str
    bone_properties: dict = dataclasses.field(default_factory=dict)  # preset.set_properties


@dataclasses.dataclass
class TakeResult:
    action: Any
    match: RigMatch
    kals: Any                       # kals_layers.LayeredKals: .source, .rig and their union
    spans: list                     # kals_layers.LayeredSpan (with .layer), clip frames
    violations: list[Violation]     # the spans merged into rows to act on, worst first
    rig_name: str                   # the armature object the take was baked onto
    frame_start: int
    frame_end: int
    scene_fps: float
    frame_scale: float              # scene frames per clip frame (scene fps / clip fps)
    report: list[str]
    # Frames whose hand the source did not track (rigs.gaps.untracked_spans, clip frames, stop
    # exclusive, plus scene_frame_start/_end): their own "untracked" category, never
    # violations and never in the KVR: the hand there is interpolated or eased to rest.
    untracked: list[dict] = dataclasses.field(default_factory=list)

    @property
    def kvr(self) -> float:
        return float(self.kals.kvr)

    @property
    def kvr_source(self) -> float:
        return float(self.kals.source.kvr)

    @property
    def kvr_rig(self) -> float | None:
        return float(self.kals.rig.kvr) if self.kals.rig is not None else None

    def scene_frames(self, row: Violation) -> tuple[int, int]:
        """A row's first and last scene frame (rows are merged in clip frames)."""
        return violations.scene_frames(row.start, row.end, self.frame_start, self.frame_scale)

    @property
    def warnings(self) -> list[str]:
        """Report lines the user must see (shown as warnings by the operators and the batch)."""
        return [line for line in self.report if line.startswith(WARNING_PREFIXES)]


# Solver report lines that mean "the take may not be what you expect".
WARNING_PREFIXES = ("rig is not upright",)


# ---------------------------------------------------------------------------- the rig

def resolve_target(context: bpy.types.Context, explicit: bpy.types.Object | None
                   ) -> bpy.types.Object:
    """The armature to animate: `explicit`, else the active object; checked for bakeability."""
    obj = explicit if explicit is not None else context.active_object
    if obj is None:
        raise SignGenError("No target rig: select your character's armature or pick one in "
                           "SignGen > Target Rig")
    if obj.type != 'ARMATURE':
        # A mesh skinned to an armature: use that armature, as an animator would expect.
        parent = obj.parent if obj.parent is not None and obj.parent.type == 'ARMATURE' else None
        modifier_rig = next((m.object for m in getattr(obj, "modifiers", ())
                             if m.type == 'ARMATURE' and m.object is not None), None)
        obj = parent or modifier_rig
        if obj is None:
            raise SignGenError(f"'{(explicit or context.active_object).name}' is a "
                               f"{(explicit or context.active_object).type.lower()}, not an "
                               "armature: select the character's armature")
    check_rig_editable(obj)
    return obj


def check_rig_editable(obj: bpy.types.Object) -> None:
    """Raise SignGenError for linked rigs and rigs in Edit mode (app.blender.bake's checks)."""
    try:
        check_bakeable(obj)
    except BakeError as exc:
        raise SignGenError(str(exc)) from exc


def _find_preset(name: str, presets: list) -> Any:
    for preset in presets:
        if getattr(preset, "name", None) == name:
            return preset
    raise SignGenError(f"Unknown rig preset '{name}' (known: "
                       f"{', '.join(p.name for p in presets)})")


def match_rig(obj: bpy.types.Object, preset: str = "AUTO", default_preset: str = "AUTO"
              ) -> RigMatch:
    """Read the armature and map its bones to SignGen roles (detected, or the given preset)."""
    try:
        presets = load_presets()
        rig = rig_from_armature(obj)
        detection = detect_preset(rig, presets)
    except PresetError as exc:
        raise SignGenError(f"Rig presets are unusable: {exc}") from exc
    except RigError as exc:
        raise SignGenError(f"Cannot read the rig '{obj.name}': {exc}") from exc
    detected = getattr(detection.preset, "name", "") if detection.preset is not None else ""
    chosen = preset if preset not in ("", "AUTO") else ""
    if not chosen and not detected and default_preset not in ("", "AUTO"):
        chosen = default_preset
    if chosen:
        chosen_preset = _find_preset(chosen, presets)
        bone_map, _prefix = chosen_preset.resolve(rig)
        message = f"preset '{chosen}' (override; detected: {detected or 'none'})"
        preset_name = chosen
    else:
        if detection.preset is None:
            raise SignGenError(f"'{obj.name}' does not look like a humanoid rig: "
                               f"{detection.message}")
        chosen_preset = detection.preset
        bone_map = dict(detection.mapped)
        message = detection.message
        preset_name = detected
    missing = [r for r in ("left_upper_arm", "left_forearm", "left_hand", "right_upper_arm",
                           "right_forearm", "right_hand") if r not in bone_map]
    if len(missing) == 6:
        raise SignGenError(f"'{obj.name}' has no arm or hand bones SignGen can drive with preset "
                           f"'{preset_name}': it is not a humanoid rig, or pick the right preset")
    props = {bone: dict(values) for bone, values in
             (getattr(chosen_preset, "set_properties", None) or {}).items()}
    return RigMatch(rig=rig, bone_map=bone_map, preset_name=preset_name,
                    detected_name=detected, message=str(message), bone_properties=props)


# ---------------------------------------------------------------------------- retarget + bake

def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


def kals_thresholds(options: TakeOptions) -> Any:
    try:
        return kals_layers.thresholds(options.kals_limits, bone_tolerance=options.bone_tolerance,
                          symmetry_tolerance=options.symmetry_tolerance,
                          torso_margin=options.torso_margin)
    except ValueError as exc:
        raise SignGenError(str(exc)) from exc


def is_symmetric(text: str, gloss: str, options: TakeOptions, num_frames: int,
                 plan: list[dict] | None = None, fps: float = 25.0) -> bool | np.ndarray:
    """The symmetry gate: ON/OFF for the whole take, or AUTO = the per-frame indicator of
    the listed symmetric signs (the plan's word ranges when the planner made the take)."""
    if options.symmetry_check == 'ON':
        return True
    if options.symmetry_check == 'OFF':
        return False
    timings = [(" ".join(item.get("words") or [item.get("text", "")]), item["start"] / fps,
                item["stop"] / fps) for item in plan or [] if "start" in item]
    return kals.symmetric_frames(text, num_frames, gloss, timings or None, fps)


def run_kals(joints: np.ndarray, mask: np.ndarray | None, text: str, gloss: str,
             options: TakeOptions, reference_lengths: np.ndarray | None = None,
             plan: list[dict] | None = None, fps: float = 25.0) -> Any:
    """core.kals.check with the take's thresholds and symmetry gate."""
    return kals.check(joints, mask=mask, reference_lengths=reference_lengths,
                      thresholds=kals_thresholds(options),
                      symmetric=is_symmetric(text, gloss, options, len(joints), plan, fps))


def take_frames(start_frame: int, num_frames: int, scene_fps_: float, source_fps: float
                ) -> np.ndarray:
    """Scene frame (float: retimed takes fall between frames) of every keypoint frame."""
    return start_frame + np.arange(num_frames) * (scene_fps_ / source_fps)


def check_take(context: bpy.types.Context, obj: bpy.types.Object, seq: KeypointSequence,
               match: RigMatch, result: Any, options: TakeOptions, fps: float,
               src_fps: float) -> Any:
    """KALS on both layers: the source clip as given, and the baked rig on the take's frames
    (kals_layers.rig_joints: numpy FK from the baked channels, checked against one depsgraph
    frame; the depsgraph on every frame where FK cannot follow). Returns a
    kals_layers.LayeredKals."""
    plan = seq.meta.get("plan")
    source = run_kals(seq.joints, seq.mask, seq.text, seq.gloss, options, plan=plan,
                      fps=seq.fps)
    rig = kals_layers.rig_check(
        context.scene, obj, match.rig, getattr(result, "bone_map", None) or match.bone_map,
        getattr(result, "fitted_joints", None), seq.joints,
        take_frames(options.start_frame, seq.num_frames, fps, src_fps),
        kals_thresholds(options),
        is_symmetric(seq.text, seq.gloss, options, seq.num_frames, plan, seq.fps))
    return kals_layers.combine(source, rig)


def retarget_options(obj: bpy.types.Object, match: RigMatch,
                     options: TakeOptions | None = None) -> RetargetOptions:
    """The solver's options for this rig: the take's arm mode (default place), hands near the
    face placed relative to the rig's own nose where its mesh shows it
    (app.blender.rig_measures)."""
    mode = (options.arm_mode if options is not None else 'PLACE').lower()
    if mode not in ARM_MODES:
        raise SignGenError(f"arm mode must be one of {', '.join(m.upper() for m in ARM_MODES)}, "
                           f"got {options.arm_mode!r}")
    return RetargetOptions(arm_mode=mode, rig_nose=rig_nose(obj, match.rig, match.bone_map))


def take_name(obj: bpy.types.Object, seq: KeypointSequence) -> str:
    words = " ".join((seq.text or seq.meta.get("id") or seq.meta.get("source") or "take")
                     .split())
    if len(words) > 28:
        words = words[:27].rstrip() + "…"
    return f"SignGen {obj.name}: {words}"


def retarget_and_bake(context: bpy.types.Context, obj: bpy.types.Object, seq: KeypointSequence,
                      options: TakeOptions, *, action_name: str | None = None,
                      progress: Any = None, match: RigMatch | None = None) -> TakeResult:
    """Retarget `seq` onto `obj`, bake it as a new take, check KALS on both layers and
    highlight the violations (options.highlight); returns the take.

    On any failure the scene is left as it was: new actions are removed and the rig's previous
    action and NLA tracks restored. `match`: this rig's `match_rig` result with the same
    options, when the caller already has it.
    """
    scene = context.scene
    check_rig_editable(obj)
    # `match`: the caller's own match_rig(obj, options...) of this press (not read twice)
    match = match or match_rig(obj, options.preset, options.default_preset)
    step = progress or (lambda _v: None)
    step(0.1)
    try:
        result = retarget(seq, match.rig, match.bone_map,
                          options=retarget_options(obj, match, options),
                          bone_properties=match.bone_properties)
    except Exception as exc:  # noqa: BLE001 - the solver's own messages, in words
        raise SignGenError(f"Retargeting onto '{obj.name}' failed: {exc}") from exc
    step(0.6)

    before = _AnimState.capture(obj, scene)
    highlighted = False
    try:
        if options.fps_mode == 'SET':
            scene.render.fps, scene.render.fps_base = int(round(seq.fps)), 1.0
        fps = scene_fps(scene)
        had_action = obj.animation_data is not None and obj.animation_data.action is not None
        action = bake_result(obj, result, action_name=action_name or take_name(obj, seq),
                             start_frame=options.start_frame, scene_fps=fps)
        action.use_fake_user = True  # a take survives even when no rig uses it any more
        action["signgen_text"] = seq.text
        if options.output_mode == 'NLA':
            _as_nla_strip(obj, action, options.start_frame, had_action)
        step(0.8)
        src_fps = float(getattr(result, "fps", seq.fps) or seq.fps)
        last = options.start_frame + int(math.floor((seq.num_frames - 1) * fps / src_fps + 1e-6))
        if options.set_frame_range:
            scene.frame_start, scene.frame_end = options.start_frame, max(last, options.start_frame)
        kals_result = check_take(context, obj, seq, match, result, options, fps, src_fps)
        bones = roles.bone_for_joint(match.bone_map)
        rows = merged_violations(kals_result.spans, match.bone_map, options)
        if options.highlight:
            highlighted = True
            # Into the take itself: on an NLA strip it is not the active action (which is
            # the user's own, and must not get our curves).
            apply_highlights(obj, kals_result, bones, start_frame=options.start_frame,
                             scene_fps=fps, source_fps=src_fps,
                             spheres=options.highlight_spheres, action=action, violations=rows)
    except BakeError as exc:
        before.restore(obj, scene, highlighted)
        raise SignGenError(str(exc)) from exc
    except Exception:
        before.restore(obj, scene, highlighted)
        raise
    step(1.0)
    gaps = untracked_spans(getattr(result, "untracked", np.zeros((0, 2), bool)), src_fps)
    for span in gaps:  # scene frames as the violations list gives them (last frame inclusive)
        span["scene_frame_start"], span["scene_frame_end"] = violations.scene_frames(
            span["start"], span["stop"] - 1, options.start_frame, fps / src_fps)
    return TakeResult(action=action, match=match, kals=kals_result, spans=list(kals_result.spans),
                      violations=rows, rig_name=obj.name, frame_start=options.start_frame,
                      frame_end=last, scene_fps=fps, frame_scale=fps / src_fps,
                      report=list(getattr(result, "report", []) or []), untracked=gaps)


def _as_nla_strip(obj: bpy.types.Object, action: Any, start: int, had_action: bool) -> None:
    """Move the freshly baked take onto its own NLA track, above the user's action.

    bake_result parked the rig's previous action on a muted 'SignGen kept' track (the last
    track). An active action evaluates ON TOP of every NLA track, so giving it back as the
    active action would override the take (issue 15). Instead it stays on its own track below
    the take, unmuted: channels the take keys play the take (its strip replaces them), channels
    only the user keyed (legs, say) keep playing. The action itself is untouched; docs/baking.md
    says how to make it active again.
    """
    anim = obj.animation_data
    slot = getattr(anim, "action_slot", None)
    kept = anim.nla_tracks[len(anim.nla_tracks) - 1] if had_action and len(anim.nla_tracks) \
        else None
    if kept is not None and kept.name.startswith(SIGNGEN_TRACK_PREFIX):
        kept.mute = False  # below the take: it plays where the take does not key
    track = anim.nla_tracks.new()  # new tracks go on top
    track.name = act._truncate_utf8(f"SignGen take: {action.name}", 60)
    strip = track.strips.new(action.name, int(start), action)
    if slot is not None and hasattr(strip, "action_slot"):
        strip.action_slot = slot
    strip.blend_type = 'REPLACE'
    anim.action = None


def merged_violations(spans: list, bone_map: dict[str, str], options: TakeOptions
                      ) -> list[Violation]:
    """The take's KALS spans as rows to act on (core.violations: merged per layer, rule and
    bone, with severities against the take's thresholds), worst first, in clip frames."""
    role_for_bone = {bone: role for role, bone in bone_map.items()}
    return violations.merge(spans, roles.bone_for_joint(bone_map), kals_thresholds(options),
                            role_for_bone=role_for_bone)


@dataclasses.dataclass
class _AnimState:
    """What a take changes on a rig and scene, to put it back when baking fails half-way."""

    action: Any
    slot: Any
    tracks: list[str]
    actions: set[str]
    fps: tuple[int, float]
    frames: tuple[int, int]

    @classmethod
    def capture(cls, obj: bpy.types.Object, scene: bpy.types.Scene) -> "_AnimState":
        anim = obj.animation_data
        return cls(action=anim.action if anim else None,
                   slot=getattr(anim, "action_slot", None) if anim else None,
                   tracks=[t.name for t in anim.nla_tracks] if anim else [],
                   actions={a.name for a in bpy.data.actions},
                   fps=(scene.render.fps, scene.render.fps_base),
                   frames=(scene.frame_start, scene.frame_end))

    def restore(self, obj: bpy.types.Object, scene: bpy.types.Scene,
                highlighted: bool = False) -> None:
        if highlighted:  # highlighting is the last step: whatever of it got made goes
            try:
                clear_highlights(obj)
            except Exception:  # noqa: BLE001 - restoring must go on regardless
                pass
        anim = obj.animation_data
        if anim is not None:
            for track in list(anim.nla_tracks):
                if track.name not in self.tracks:
                    anim.nla_tracks.remove(track)
            anim.action = self.action
            if self.slot is not None and hasattr(anim, "action_slot"):
                anim.action_slot = self.slot
        for action in list(bpy.data.actions):
            if action.name not in self.actions:
                bpy.data.actions.remove(action)
        scene.render.fps, scene.render.fps_base = self.fps
        scene.frame_start, scene.frame_end = self.frames
