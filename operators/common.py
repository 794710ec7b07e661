"""What every SignGen operator shares: one place that turns failures into a report (never a
traceback), drives the progress bar, and reads the panel's settings and preferences."""
from __future__ import annotations

import sys
import traceback
from typing import Any, Callable

import bpy

from ..app.take import SignGenError, TakeOptions


class SignGenOperatorMixin:
    """Subclasses implement `run(context, progress) -> set[str]`; `execute` wraps it."""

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


def report_warnings(operator: Any, take: Any) -> None:
    """The take's warnings (e.g. a rig that is not upright) as WARNING reports."""
    for line in getattr(take, "warnings", ()):
        operator.report({'WARNING'}, line)


def settings_of(context: bpy.types.Context) -> Any:
    return context.scene.signgen


def prefs_of(context: bpy.types.Context) -> Any:
    from ..signgen_addon.preferences import get_prefs
    return get_prefs(context)


def take_options(context: bpy.types.Context) -> TakeOptions:
    return TakeOptions.from_settings(settings_of(context), prefs_of(context).default_preset)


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
    from ..app.take import resolve_target
    return resolve_target(context, settings_of(context).target_rig)
