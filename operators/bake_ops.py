"""Retarget & Bake the stored clip, detect the rig's preset, clear highlights, jump to a
violation."""
from __future__ import annotations

import bpy
from bpy.props import IntProperty

from ..app.blender.highlight import clear_highlights
from ..app.errors import SignGenError
from ..app.keypoints import has_stored_sequence, stored_sequence
from ..app.take import match_rig, retarget_and_bake
from .common import (SignGenOperatorMixin, focus_violation, quick_target_problem,
                     report_warnings, settings_of, show_match, show_take, take_options, target_of)


class SIGNGEN_OT_retarget_bake(SignGenOperatorMixin, bpy.types.Operator):
    """Retarget the generated or imported skeleton onto the target rig and bake a new take"""

    bl_idname = "signgen.retarget_bake"
    bl_label = "Retarget & Bake"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def problem(cls, context: bpy.types.Context) -> str:
        problem = quick_target_problem(context)
        if not problem and not has_stored_sequence(context.scene):
            problem = "Nothing to bake yet: Generate a sentence or Import keypoints first"
        return problem

    def run(self, context, progress) -> set[str]:
        seq = stored_sequence(context.scene)
        if seq is None:
            raise SignGenError("Nothing to bake yet: Generate a sentence or Import keypoints "
                               "first")
        obj = target_of(context)
        take = retarget_and_bake(context, obj, seq, take_options(context), progress=progress)
        show_take(settings_of(context), take)
        report_warnings(self, take)
        self.report({'INFO'}, f"Baked '{take.action.name}' onto '{obj.name}' (frames "
                    f"{take.frame_start}-{take.frame_end}, {len(take.violations)} violations "
                    f"from {len(take.spans)} KALS spans)")
        return {'FINISHED'}


class SIGNGEN_OT_detect_rig(SignGenOperatorMixin, bpy.types.Operator):
    """Detect which rig preset (bone naming) the target rig follows"""

    bl_idname = "signgen.detect_rig"
    bl_label = "Detect Preset"
    bl_options = {'REGISTER', 'UNDO'}  # it writes the detection into the scene's settings

    @classmethod
    def problem(cls, context: bpy.types.Context) -> str:
        return quick_target_problem(context)

    def run(self, context, progress) -> set[str]:
        obj = target_of(context)
        match = match_rig(obj, "AUTO")
        show_match(settings_of(context), match)
        self.report({'INFO'}, f"'{obj.name}': {match.preset_name} ({len(match.bone_map)} "
                    "bones mapped)")
        return {'FINISHED'}


class SIGNGEN_OT_clear_highlights(SignGenOperatorMixin, bpy.types.Operator):
    """Remove the KALS violation colours from the rig and empty the violations list"""

    bl_idname = "signgen.clear_highlights"
    bl_label = "Clear Highlights"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, progress) -> set[str]:
        settings = settings_of(context)
        rigs = {bpy.data.objects.get(v.rig) for v in settings.violations}
        obj = settings.target_rig or context.active_object
        rigs.add(obj)
        rigs = {r for r in rigs if r is not None and r.type == 'ARMATURE'}
        for rig in rigs:
            if rig.library is None:
                clear_highlights(rig)
        count = len(settings.violations)
        settings.violations.clear()
        settings["violation_index"] = -1
        self.report({'INFO'}, f"Cleared {count} violations on {len(rigs)} rig(s)")
        return {'FINISHED'}


class SIGNGEN_OT_jump_to_violation(SignGenOperatorMixin, bpy.types.Operator):
    """Go to the first frame of a KALS violation and select its bone"""

    bl_idname = "signgen.jump_to_violation"
    bl_label = "Jump to Violation"
    bl_options = {'REGISTER', 'UNDO'}

    index: IntProperty(name="Index", default=-1,
                       description="Row of the violations list; -1 = the selected row")

    @classmethod
    def description(cls, context, properties) -> str:
        """The row in words: the violations list's tooltip."""
        settings = getattr(context.scene, "signgen", None)
        if settings is not None:
            index = properties.index if properties.index >= 0 else settings.violation_index
            if 0 <= index < len(settings.violations) and settings.violations[index].tooltip:
                return settings.violations[index].tooltip
        return cls.__doc__

    def run(self, context, progress) -> set[str]:
        settings = settings_of(context)
        index = self.index if self.index >= 0 else settings.violation_index
        if not 0 <= index < len(settings.violations):
            raise SignGenError(f"No violation number {index}: the list has "
                               f"{len(settings.violations)}")
        focus_violation(context, settings.violations[index])
        settings["violation_index"] = index  # the detail box shows it (no second jump)
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_retarget_bake, SIGNGEN_OT_detect_rig, SIGNGEN_OT_clear_highlights,
           SIGNGEN_OT_jump_to_violation)
