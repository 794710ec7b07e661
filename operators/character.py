"""Add the project's default character (Rigify human with a simple skinned body)."""
from __future__ import annotations

import bpy

from ..app.blender.character_cache import LAST_SOURCE, add_default_character
from .common import SignGenOperatorMixin, settings_of


class SIGNGEN_OT_add_default_character(SignGenOperatorMixin, bpy.types.Operator):
    """Add SignGen's default character (a Rigify human rig with a simple body) and target it"""

    bl_idname = "signgen.add_default_character"
    bl_label = "Add Default Character"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def problem(cls, context: bpy.types.Context) -> str:
        if context.mode not in {'OBJECT', 'POSE'}:
            return "Switch to Object mode to add a character"
        return ""

    def run(self, context, progress) -> set[str]:
        rig = add_default_character(context, progress=progress)
        settings_of(context).target_rig = rig
        how = "from the cache" if LAST_SOURCE["source"] == "cache" else "generated, now cached"
        self.report({'INFO'}, f"Added '{rig.name}' ({len(rig.data.bones)} bones, {how})")
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_add_default_character,)
