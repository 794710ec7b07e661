"""What every SignGen operator shares: one place that turns failures into a report (never a
traceback), drives the progress bar, reads the panel's settings and the preferences, and
shows what the application layer (app/) returned in the panel's result fields."""
from __future__ import annotations

import dataclasses
import sys
import traceback
from typing import Any, Callable

import bpy

from ..app.blender.selection import focus
from ..app.errors import SignGenError
from ..app.take import RigMatch, TakeOptions, TakeResult, resolve_target
from ..core.violations import describe, short_name

# The extension's root package ("signgen" in tests, "bl_ext.<repo>.signgen" in Blender): the
# name Blender files add-on preferences under.
ADDON_ID: str = __package__.rsplit(".", 1)[0]


class SignGenOperatorMixin:
    """Subclasses implement `run(context, progress) -> set[str]`; `execute` wraps it. Those that
    cannot always run say why in `problem(context)` (poll shows it on the greyed-out button)."""

    @classmethod
    def problem(cls, context: bpy.types.Context) -> str:
        """Why the operator cannot run now; '' when it can (cheap: poll calls it on redraw)."""
        return ""

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        problem = cls.problem(context)
        if problem:
            cls.poll_message_set(problem)
        return not problem

    def run(self, context: bpy.types.Context, progress: Callable[[float], None]) -> set[str]:
        raise NotImplementedError

    def execute(self, context: bpy.types.Context) -> set[str]:
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            return self.run(context, lambda v: wm.progress_update(int(100 * v)))
        except SignGenError as exc:
            self.report({'ERROR'}, str(exc))
        except Exception as exc:  # noqa: BLE001 - a bug elsewhere: one line for the user
            traceback.print_exc(file=sys.stderr)  # the details, for the console / a bug report
            self.report({'ERROR'}, f"{type(exc).__name__}: {exc}")
        finally:
            wm.progress_end()
        return {'CANCELLED'}


# ---------------------------------------------------------------------------- reading

@dataclasses.dataclass(frozen=True)
class Prefs:
    """The preferences as plain values, defaults when the add-on is not installed through the
    Preferences (tests register the package directly)."""

    checkpoint_path: str = ""
    backend: str = "auto"
    default_preset: str = "AUTO"
    lexicon_dirs: tuple[str, ...] = ()


def get_prefs(context: bpy.types.Context | None = None) -> Prefs:
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    if addon is None or addon.preferences is None:
        return Prefs()
    p = addon.preferences
    dirs = tuple(d.strip() for d in p.lexicon_dirs.split(";") if d.strip())
    return Prefs(checkpoint_path=bpy.path.abspath(p.checkpoint_path) if p.checkpoint_path else "",
                 backend=p.backend, default_preset=p.default_preset, lexicon_dirs=dirs)


def settings_of(context: bpy.types.Context) -> Any:
    return context.scene.signgen


def prefs_of(context: bpy.types.Context) -> Prefs:
    return get_prefs(context)


def take_options(context: bpy.types.Context) -> TakeOptions:
    """The panel's Options (and the preferences' default preset) as a take's options."""
    settings = settings_of(context)
    return TakeOptions(start_frame=settings.start_frame, fps_mode=settings.fps_mode,
                       output_mode=settings.output_mode, set_frame_range=settings.set_frame_range,
                       preset=settings.preset, default_preset=prefs_of(context).default_preset,
                       bone_tolerance=settings.bone_tolerance,
                       symmetry_tolerance=settings.symmetry_tolerance,
                       torso_margin=settings.torso_margin, symmetry_check=settings.symmetry_check,
                       kals_limits=settings.kals_limits, arm_mode=settings.arm_mode,
                       highlight=settings.highlight)


def sentence_of(settings: Any) -> str:
    """The sentence to sign, from the text field or the chosen Text datablock."""
    if settings.use_text_block:
        if settings.text_block is None:
            raise SignGenError("'Use Text Datablock' is on but no Text is chosen: pick one or "
                               "turn the option off")
        text = settings.text_block.as_string()
    else:
        text = settings.text
    if not text.strip():
        raise SignGenError("The sentence is empty: type a sentence to sign")
    return text.strip()


def quick_target_problem(context: bpy.types.Context) -> str:
    """Why no rig can be baked on (cheap enough for poll); '' when there is a candidate."""
    settings = getattr(context.scene, "signgen", None)
    if settings is None:
        return "SignGen is not registered on this scene"
    obj = settings.target_rig or context.active_object
    if obj is None:
        return "Select your character's armature (or set SignGen > Target Rig)"
    if obj.type != 'ARMATURE':
        has_rig = (obj.parent is not None and obj.parent.type == 'ARMATURE') or any(
            m.type == 'ARMATURE' and m.object is not None for m in getattr(obj, "modifiers", ()))
        if not has_rig:
            return f"'{obj.name}' is not an armature: select the character's armature"
        return ""
    if obj.mode == 'EDIT':
        return f"'{obj.name}' is in Edit mode: switch to Object or Pose mode"
    if obj.library is not None:
        return (f"'{obj.name}' is linked from a library: make it local (Object > Relations > "
                "Make Local > Selected Objects and Data)")
    return ""


def target_of(context: bpy.types.Context) -> bpy.types.Object:
    return resolve_target(context, settings_of(context).target_rig)


# ---------------------------------------------------------------------------- showing

def show_match(settings: Any, match: RigMatch) -> None:
    """The rig's detected preset in the Target Rig panel."""
    settings.detected_preset = match.detected_name or match.preset_name
    settings.detection_message = match.message[:200]


def show_take(settings: Any, take: TakeResult) -> None:
    """The take in the panel: its preset, action, KVRs and the violations list (the take's
    merged rows, worst first, in scene frames)."""
    show_match(settings, take.match)
    settings.last_action = take.action.name
    settings.last_kvr = take.kvr
    settings.last_kvr_source = take.kvr_source
    settings.last_kvr_rig = take.kvr_rig if take.kvr_rig is not None else -1.0
    settings.violations.clear()
    for row in take.violations:
        item = settings.violations.add()
        item.rule, item.joint, item.layer = row.rule, row.group, row.layer
        item.detail = ", ".join(d.replace("_", " ") for d in row.details)[:200]
        item.bone, item.rig, item.label = row.bone, take.rig_name, row.label
        item.frame_start, item.frame_end = take.scene_frames(row)
        item.peak, item.severity, item.unit = row.peak, row.severity, row.unit
        item.score, item.num_spans = row.score, row.num_spans
        item.joints_text = ", ".join(short_name(j) for j in row.joints)[:400]
        item.tooltip = describe(row, item.frame_start, item.frame_end)[:800]
    # -1: nothing selected, so filling the list does not jump the playhead.
    settings["violation_index"] = -1


def focus_violation(context: bpy.types.Context, item: Any) -> None:
    """Jump to the first frame of a violations-list row and select its bone."""
    focus(context.scene, item.frame_start, item.rig, item.bone)


def report_warnings(operator: Any, take: TakeResult) -> None:
    """The take's warnings (e.g. a rig that is not upright) as WARNING reports."""
    for line in take.warnings:
        operator.report({'WARNING'}, line)
