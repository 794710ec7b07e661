"""The steps every SignGen entry point shares (panel operators and the batch script):
find and check the target rig, produce keypoints (generator / planner / file), retarget, bake,
check KALS on the source keypoints and on the baked rig (operators.kals_layers) and record the
violations of both layers.

Each step is a thin call into the owning area's API (core.io, model, rigs, core.kals); they are
imported inside the functions so the Blender layer registers even while an area is incomplete,
and so a missing piece shows as one clear error on the button that needs it.
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import bpy
import numpy as np

from ..core.sequence import KeypointSequence
from ..core.skeleton import FINGER_CHAINS, FINGERS, HAND_POINT_NAMES, JOINT_NAMES, SIDES


class SignGenError(Exception):
    """A user-facing problem: the message says what is wrong and what to do; nothing changed."""


# ---------------------------------------------------------------------------- options

@dataclasses.dataclass
class TakeOptions:
    """What a take needs besides the keypoints and the rig (the panel's Options, or batch args)."""

    start_frame: int = 1
    fps_mode: str = 'KEEP'          # 'KEEP' scene fps (retime) | 'SET' scene fps to the clip's
    output_mode: str = 'ACTION'     # 'ACTION' new active action | 'NLA' new NLA strip
    set_frame_range: bool = True
    preset: str = "AUTO"
    default_preset: str = "AUTO"
    bone_tolerance: float = 0.05
    symmetry_tolerance: float = 0.25
    torso_margin: float = 0.05
    symmetry_check: str = 'AUTO'    # 'AUTO' | 'ON' | 'OFF'
    kals_limits: str = 'CALIBRATED'  # 'CALIBRATED' (training percentiles) | 'ANATOMICAL'
    highlight: bool = True
    highlight_spheres: bool = False  # red spheres on violating bones (visible in renders)

    @classmethod
    def from_settings(cls, settings: Any, default_preset: str = "AUTO") -> "TakeOptions":
        return cls(start_frame=settings.start_frame, fps_mode=settings.fps_mode,
                   output_mode=settings.output_mode, set_frame_range=settings.set_frame_range,
                   preset=settings.preset, default_preset=default_preset,
                   bone_tolerance=settings.bone_tolerance,
                   symmetry_tolerance=settings.symmetry_tolerance,
                   torso_margin=settings.torso_margin, symmetry_check=settings.symmetry_check,
                   kals_limits=getattr(settings, "kals_limits", 'CALIBRATED'),
                   highlight=settings.highlight)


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
    frame_start: int
    frame_end: int
    scene_fps: float
    report: list[str]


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
    """Raise SignGenError for linked rigs and rigs in Edit mode (rigs.bake's own checks)."""
    from ..rigs.bake import BakeError, check_bakeable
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
    from ..rigs.blender_rig import rig_from_armature
    from ..rigs.presets import PresetError, detect_preset, load_presets
    try:
        presets = load_presets()
        rig = rig_from_armature(obj)
        detection = detect_preset(rig, presets)
    except PresetError as exc:
        raise SignGenError(f"Rig presets are unusable: {exc}") from exc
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


def joint_bones(bone_map: dict[str, str]) -> dict[str, str]:
    """Bone of the rig for every joint name of the 50-joint skeleton (where the rig has one):
    a joint belongs to the bone that starts there (the elbow to the forearm); finger tips to the
    last finger bone."""
    out: dict[str, str] = {}

    def put(joint: str, *roles: str) -> None:
        for role in roles:
            if role in bone_map:
                out[joint] = bone_map[role]
                return

    put("nose", "head", "neck")
    put("neck", "neck", "chest", "spine")
    for side in SIDES:
        put(f"{side}_shoulder", f"{side}_upper_arm", f"{side}_shoulder")
        put(f"{side}_elbow", f"{side}_forearm")
        put(f"{side}_wrist", f"{side}_hand")
        put(f"{side}_hand_wrist", f"{side}_hand")
        for finger in FINGERS:
            for k, local in enumerate(FINGER_CHAINS[finger]):
                joint = f"{side}_hand_{HAND_POINT_NAMES[local]}"
                roles = [f"{side}_{finger}_{n}" for n in range(min(k + 1, 3), 0, -1)]
                put(joint, *roles, f"{side}_hand")
    return {j: b for j, b in out.items() if j in JOINT_NAMES}


# ---------------------------------------------------------------------------- keypoints

_GENERATORS: dict[tuple[str, str], Any] = {}


def get_generator(checkpoint: str = "", backend: str = "auto") -> Any:
    """The generator for a checkpoint/backend, loaded once per session."""
    key = (checkpoint or "", backend or "auto")
    if key in _GENERATORS:
        return _GENERATORS[key]
    if checkpoint and not os.path.isfile(checkpoint):
        raise SignGenError(f"Checkpoint not found: {checkpoint} (fix the path in the add-on "
                           "preferences, or clear it to use the bundled model)")
    try:
        from ..model.inference import Generator, GeneratorError
    except ImportError as exc:
        raise SignGenError(f"The neural generator is not available in this build ({exc})"
                           ) from exc
    try:
        _GENERATORS[key] = Generator.load(path=checkpoint or None, backend=backend or "auto")
    except GeneratorError as exc:
        raise SignGenError(f"Cannot load the generator: {exc}") from exc
    except FileNotFoundError as exc:
        raise SignGenError(f"Checkpoint not found: {checkpoint or exc}") from exc
    except Exception as exc:  # noqa: BLE001 - corrupt files raise anything; say which file
        raise SignGenError(f"Checkpoint {checkpoint or '(bundled)'} is unusable: "
                           f"{type(exc).__name__}: {exc}") from exc
    return _GENERATORS[key]


def _generator_installed() -> bool:
    import importlib.util
    return importlib.util.find_spec(f"{__package__.rsplit('.', 1)[0]}.model.inference") is not None


def generate_keypoints(text: str, *, sign_language: str = "gsg", spoken_language: str = "de",
                       seed: int = 0, speed: float = 1.0, checkpoint: str = "",
                       backend: str = "auto", lexicon_dirs: tuple[str, ...] = ()
                       ) -> tuple[KeypointSequence, list[tuple[str, str]]]:
    """Keypoints for `text`: the lexicon planner (lexicon signs, fingerspelling, generated
    phrases) when it is installed, else the generator alone. Returns the sequence and the
    planner's (word, kind) list (empty from the generator alone)."""
    text = (text or "").strip()
    if not text:
        raise SignGenError("The sentence is empty: type a sentence (or pick a Text datablock "
                           "that holds one)")
    try:
        from ..model import planner
    except ImportError:
        planner = None
    if checkpoint or planner is None:
        generator = get_generator(checkpoint, backend)
    else:
        # The planner signs lexicon words and fingerspelling without the neural generator, and
        # loads the bundled one itself when a phrase needs it (its error then says why).
        try:
            generator = get_generator("", backend) if _generator_installed() else None
        except SignGenError:
            generator = None
    try:
        if planner is not None:
            planned = planner.plan_and_generate(
                text, sign_language=sign_language, generator=generator,
                lexicon_dirs=list(lexicon_dirs) or None, seed=seed, speed=speed)
            seq, words = planned.sequence, [tuple(w) for w in planned.words]
        else:
            seq, words = generator.generate(text, language=spoken_language, seed=seed,
                                            speed=speed), []
    except SignGenError:
        raise
    except Exception as exc:  # noqa: BLE001 - GeneratorError, PlanError ..., shown in words
        raise SignGenError(f"Generation failed: {exc}") from exc
    seq.meta.setdefault("source", "generator")
    seq.meta["sign_language"] = sign_language
    if not seq.text:
        seq.text = text
    return seq, words


def load_keypoint_file(path: str, index: int = 0) -> tuple[KeypointSequence, int]:
    """Clip `index` of a keypoint file/folder (.pose, .skels, OpenPose folder, .npz) and the
    number of clips the file holds."""
    from ..core.io import load_keypoints
    from ..core.sequence import KeypointError
    if not path or not os.path.exists(path):
        raise SignGenError(f"Keypoint file not found: {path or '(none given)'}")
    if os.path.isfile(path) and path.lower().endswith(".json"):
        path = os.path.dirname(path)  # one frame of an OpenPose clip: the clip is its folder
    try:
        clips = load_keypoints(path)
    except KeypointError as exc:
        raise SignGenError(str(exc)) from exc
    except (OSError, ValueError) as exc:
        raise SignGenError(f"{path}: {exc}") from exc
    if not clips:
        raise SignGenError(f"{path}: no keypoint sequence found")
    if not 0 <= index < len(clips):
        raise SignGenError(f"{path} holds {len(clips)} clips; clip {index} does not exist")
    return clips[index], len(clips)


# ---------------------------------------------------------------------------- the stored clip

_STORE_KEY = "signgen_keypoints"


def store_sequence(scene: bpy.types.Scene, seq: KeypointSequence, label: str) -> None:
    """Keep the clip on the scene (an ID property: saved with the .blend and undone with it),
    so Retarget & Bake and Export can use what Generate or Import produced."""
    scene[_STORE_KEY] = {
        "joints": seq.joints.astype(np.float32).ravel().tolist(),
        "confidence": seq.confidence.astype(np.float32).ravel().tolist(),
        "frames": seq.num_frames, "fps": float(seq.fps), "text": seq.text, "gloss": seq.gloss,
        "source": str(seq.meta.get("source", "")), "format": str(seq.meta.get("format", "")),
    }
    scene.signgen.keypoints_label = label


def stored_sequence(scene: bpy.types.Scene) -> KeypointSequence | None:
    data = scene.get(_STORE_KEY)
    if data is None:
        return None
    frames = int(data["frames"])
    joints = np.asarray(data["joints"].to_list() if hasattr(data["joints"], "to_list")
                        else data["joints"], dtype=np.float32).reshape(frames, -1, 3)
    conf = np.asarray(data["confidence"].to_list() if hasattr(data["confidence"], "to_list")
                      else data["confidence"], dtype=np.float32).reshape(frames, -1)
    return KeypointSequence(joints=joints, confidence=conf, fps=float(data["fps"]),
                            text=str(data.get("text", "")), gloss=str(data.get("gloss", "")),
                            meta={"source": str(data.get("source", "")),
                                  "format": str(data.get("format", ""))})


def clear_stored_sequence(scene: bpy.types.Scene) -> None:
    if _STORE_KEY in scene:
        del scene[_STORE_KEY]


# ---------------------------------------------------------------------------- retarget + bake

def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


def kals_thresholds(options: TakeOptions) -> Any:
    from .kals_layers import thresholds
    try:
        return thresholds(options.kals_limits, bone_tolerance=options.bone_tolerance,
                          symmetry_tolerance=options.symmetry_tolerance,
                          torso_margin=options.torso_margin)
    except ValueError as exc:
        raise SignGenError(str(exc)) from exc


def is_symmetric(text: str, gloss: str, options: TakeOptions, num_frames: int,
                 plan: list[dict] | None = None, fps: float = 25.0) -> bool | np.ndarray:
    """The symmetry gate: ON/OFF for the whole take, or AUTO = the per-frame indicator of
    the listed symmetric signs (the plan's word ranges when the planner made the take)."""
    from ..core import kals
    if options.symmetry_check == 'ON':
        return True
    if options.symmetry_check == 'OFF':
        return False
    timings = [(" ".join(item.get("words") or [item.get("text", "")]), item["start"] / fps,
                item["stop"] / fps) for item in plan or [] if "start" in item]
    return kals.symmetric_frames(text, num_frames, gloss, timings or None, fps)


def run_kals(joints: np.ndarray, mask: np.ndarray | None, text: str, gloss: str,
             options: TakeOptions, reference_lengths: np.ndarray | None = None,
             plan: list[dict] | None = None) -> Any:
    """core.kals.check with the take's thresholds and symmetry gate."""
    from ..core import kals
    return kals.check(joints, mask=mask, reference_lengths=reference_lengths,
                      thresholds=kals_thresholds(options),
                      symmetric=is_symmetric(text, gloss, options, len(joints), plan))


def take_frames(start_frame: int, num_frames: int, scene_fps_: float, source_fps: float
                ) -> np.ndarray:
    """Scene frame (float: retimed takes fall between frames) of every keypoint frame."""
    return start_frame + np.arange(num_frames) * (scene_fps_ / source_fps)


def check_take(context: bpy.types.Context, obj: bpy.types.Object, seq: KeypointSequence,
               match: RigMatch, result: Any, options: TakeOptions, fps: float,
               src_fps: float) -> Any:
    """KALS on both layers: the source clip as given, and the baked rig evaluated through the
    depsgraph on the take's frames. Returns a kals_layers.LayeredKals."""
    from . import kals_layers
    plan = seq.meta.get("plan")
    source = run_kals(seq.joints, seq.mask, seq.text, seq.gloss, options, plan=plan)
    rig = kals_layers.rig_check(
        context.scene, obj, match.rig, getattr(result, "bone_map", None) or match.bone_map,
        getattr(result, "fitted_joints", None), seq.joints,
        take_frames(options.start_frame, seq.num_frames, fps, src_fps),
        kals_thresholds(options),
        is_symmetric(seq.text, seq.gloss, options, seq.num_frames, plan, seq.fps))
    return kals_layers.combine(source, rig)


def take_name(obj: bpy.types.Object, seq: KeypointSequence) -> str:
    words = " ".join((seq.text or seq.meta.get("id") or seq.meta.get("source") or "take")
                     .split())
    if len(words) > 28:
        words = words[:27].rstrip() + "…"
    return f"SignGen {obj.name}: {words}"


def retarget_and_bake(context: bpy.types.Context, obj: bpy.types.Object, seq: KeypointSequence,
                      options: TakeOptions, *, action_name: str | None = None,
                      progress: Any = None) -> TakeResult:
    """Retarget `seq` onto `obj`, bake it as a new take, check KALS and fill the violations list.

    On any failure the scene is left as it was: new actions are removed and the rig's previous
    action and NLA tracks restored.
    """
    from ..rigs.bake import BakeError, bake_result
    from ..rigs.solver import retarget
    scene = context.scene
    check_rig_editable(obj)
    match = match_rig(obj, options.preset, options.default_preset)
    step = progress or (lambda _v: None)
    step(0.1)
    try:
        result = retarget(seq, match.rig, match.bone_map, bone_properties=match.bone_properties)
    except Exception as exc:  # noqa: BLE001 - the solver's own messages, in words
        raise SignGenError(f"Retargeting onto '{obj.name}' failed: {exc}") from exc
    step(0.6)

    before = _AnimState.capture(obj, scene)
    highlighted = False
    try:
        if options.fps_mode == 'SET':
            scene.render.fps, scene.render.fps_base = int(round(seq.fps)), 1.0
        fps = scene_fps(scene)
        action = bake_result(obj, result, action_name=action_name or take_name(obj, seq),
                             start_frame=options.start_frame, scene_fps=fps)
        action.use_fake_user = True  # a take survives even when no rig uses it any more
        action["signgen_text"] = seq.text
        if options.output_mode == 'NLA':
            _as_nla_strip(obj, action, options.start_frame)
        step(0.8)
        src_fps = float(getattr(result, "fps", seq.fps) or seq.fps)
        last = options.start_frame + int(math.floor((seq.num_frames - 1) * fps / src_fps + 1e-6))
        if options.set_frame_range:
            scene.frame_start, scene.frame_end = options.start_frame, max(last, options.start_frame)
        kals_result = check_take(context, obj, seq, match, result, options, fps, src_fps)
        fill_violations(scene, obj, kals_result.spans, joint_bones(match.bone_map),
                        options.start_frame, fps / src_fps)
        if options.highlight:
            highlighted = True
            # Into the take itself: on an NLA strip it is not the active action (which is
            # the user's own, and must not get our curves).
            _highlight(obj, kals_result, joint_bones(match.bone_map), start_frame=
                       options.start_frame, scene_fps=fps, source_fps=src_fps,
                       spheres=options.highlight_spheres, action=action)
    except BakeError as exc:
        before.restore(obj, scene, highlighted)
        raise SignGenError(str(exc)) from exc
    except Exception:
        before.restore(obj, scene, highlighted)
        raise
    settings = scene.signgen
    settings.detected_preset = match.detected_name or match.preset_name
    settings.detection_message = match.message[:200]
    settings.last_action = action.name
    settings.last_kvr = float(kals_result.kvr)
    settings.last_kvr_source = float(kals_result.source.kvr)
    settings.last_kvr_rig = float(kals_result.rig.kvr) if kals_result.rig is not None else -1.0
    step(1.0)
    return TakeResult(action=action, match=match, kals=kals_result, spans=list(kals_result.spans),
                      frame_start=options.start_frame, frame_end=last, scene_fps=fps,
                      report=list(getattr(result, "report", []) or []))


def _as_nla_strip(obj: bpy.types.Object, action: Any, start: int) -> None:
    """Move the freshly baked take onto its own NLA track and give the rig back the action it
    had before (bake_result parked that on a muted 'SignGen kept' track)."""
    from ..rigs import actions as act
    from ..rigs.bake import SIGNGEN_TRACK_PREFIX
    anim = obj.animation_data
    slot = getattr(anim, "action_slot", None)
    kept = next((t for t in reversed(anim.nla_tracks)
                 if t.name.startswith(SIGNGEN_TRACK_PREFIX)), None)
    track = anim.nla_tracks.new()
    track.name = act._truncate_utf8(f"SignGen take: {action.name}", 60)
    strip = track.strips.new(action.name, int(start), action)
    if slot is not None and hasattr(strip, "action_slot"):
        strip.action_slot = slot
    anim.action = None
    if kept is not None and len(kept.strips) == 1:
        previous = kept.strips[0]
        prev_action, prev_slot = previous.action, getattr(previous, "action_slot", None)
        anim.nla_tracks.remove(kept)
        act.assign_action(obj, prev_action, prev_slot)


def _highlight(obj: bpy.types.Object, kals_result: Any, bones: dict[str, str],
               **timing: Any) -> None:
    try:
        from ..signgen_addon.highlight import apply_highlights
    except ImportError:
        return  # the highlight module is optional; the violations list still shows everything
    apply_highlights(obj, kals_result, bones, **timing)


def fill_violations(scene: bpy.types.Scene, obj: bpy.types.Object, spans: list,
                    bones: dict[str, str], start_frame: int, frame_scale: float) -> None:
    """Replace the violations list with `spans` (clip frames mapped to scene frames)."""
    settings = scene.signgen
    settings.violations.clear()
    for span in spans:
        item = settings.violations.add()
        item.rule, item.joint, item.detail = span.rule, span.joint, span.detail
        item.layer = getattr(span, "layer", "")
        item.bone = bones.get(span.joint, "")
        item.rig = obj.name
        item.frame_start = start_frame + int(round(span.start * frame_scale))
        item.frame_end = start_frame + int(round(span.end * frame_scale))
        item.peak = float(span.peak)
    # -1: nothing selected, so filling the list does not jump the playhead.
    settings["violation_index"] = -1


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
                from ..signgen_addon.highlight import clear_highlights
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
