"""3D Viewport > Sidebar > SignGen: input, target rig, options, actions and the violations list."""
from __future__ import annotations

import bpy

from .properties import AUTO_PRESET


class _SignGenPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "SignGen"


def _target(context: bpy.types.Context) -> bpy.types.Object | None:
    settings = context.scene.signgen
    if settings.target_rig is not None:
        return settings.target_rig
    obj = context.active_object
    return obj if obj is not None and obj.type == 'ARMATURE' else None


class SIGNGEN_PT_main(_SignGenPanel, bpy.types.Panel):
    bl_idname = "SIGNGEN_PT_main"
    bl_label = "SignGen"

    def draw(self, context: bpy.types.Context) -> None:
        settings = context.scene.signgen
        layout = self.layout
        col = layout.column(align=True)
        row = col.row(align=True)
        row.scale_y = 1.4
        row.operator("signgen.sign", icon='PLAY')
        row = col.row(align=True)
        row.operator("signgen.generate", icon='OUTLINER_OB_EMPTY')
        row.operator("signgen.retarget_bake", icon='ARMATURE_DATA')
        row = col.row(align=True)
        row.operator("signgen.import_keypoints", icon='IMPORT')
        row.operator("signgen.import_video", icon='FILE_MOVIE')
        row.operator("signgen.export", icon='EXPORT')
        if settings.keypoints_label:
            layout.label(text=f"Keypoints: {settings.keypoints_label}", icon='INFO')
        if settings.plan_words:
            layout.label(text=settings.plan_words, icon='SORTALPHA')
        if settings.last_action:
            kvr = f", KVR {settings.last_kvr:.0%}" if settings.last_kvr >= 0 else ""
            layout.label(text=f"Last take: {settings.last_action}{kvr}", icon='ACTION')
            if settings.last_kvr_source >= 0 and settings.last_kvr_rig >= 0:
                layout.label(text=f"KVR source {settings.last_kvr_source:.0%}, "
                                  f"rig {settings.last_kvr_rig:.0%}", icon='BONE_DATA')


class SIGNGEN_PT_input(_SignGenPanel, bpy.types.Panel):
    bl_idname = "SIGNGEN_PT_input"
    bl_label = "Input"
    bl_parent_id = "SIGNGEN_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        settings = context.scene.signgen
        layout = self.layout
        layout.prop(settings, "use_text_block")
        if settings.use_text_block:
            layout.prop(settings, "text_block")
        else:
            layout.prop(settings, "text", text="")
        col = layout.column()
        col.use_property_split = True
        col.prop(settings, "sign_language")
        col.prop(settings, "spoken_language")


class SIGNGEN_PT_target(_SignGenPanel, bpy.types.Panel):
    bl_idname = "SIGNGEN_PT_target"
    bl_label = "Target Rig"
    bl_parent_id = "SIGNGEN_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        settings = context.scene.signgen
        layout = self.layout
        layout.use_property_split = True
        layout.prop(settings, "target_rig", text="Rig")
        target = _target(context)
        if settings.target_rig is None:
            layout.label(text=f"Active armature: {target.name}" if target
                         else "No armature selected", icon='INFO' if target else 'ERROR')
        layout.prop(settings, "preset")
        row = layout.row(align=True)
        row.operator("signgen.detect_rig", icon='VIEWZOOM')
        if settings.target_rig is not None and not settings.detected_preset \
                and settings.detection_message:
            layout.label(text=settings.detection_message, icon='ERROR')
        if settings.detected_preset:
            box = layout.box()
            box.label(text=f"Detected: {settings.detected_preset}", icon='CHECKMARK')
            if settings.detection_message:
                box.label(text=settings.detection_message)
            if settings.preset != AUTO_PRESET:
                box.label(text=f"Overridden by: {settings.preset}", icon='MODIFIER')
        layout.operator("signgen.add_default_character", icon='OUTLINER_OB_ARMATURE')


class SIGNGEN_PT_options(_SignGenPanel, bpy.types.Panel):
    bl_idname = "SIGNGEN_PT_options"
    bl_label = "Options"
    bl_parent_id = "SIGNGEN_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context: bpy.types.Context) -> None:
        settings = context.scene.signgen
        layout = self.layout
        layout.use_property_split = True
        col = layout.column()
        col.prop(settings, "start_frame")
        col.prop(settings, "fps_mode")
        col.prop(settings, "set_frame_range")
        col.prop(settings, "speed")
        col.prop(settings, "seed")
        col.prop(settings, "output_mode")
        col = layout.column(heading="KALS")
        col.prop(settings, "kals_limits")
        col.prop(settings, "bone_tolerance")
        col.prop(settings, "torso_margin")
        col.prop(settings, "symmetry_check")
        sub = col.column()
        sub.active = settings.symmetry_check != 'OFF'
        sub.prop(settings, "symmetry_tolerance")
        col.prop(settings, "highlight")


class SIGNGEN_PT_violations(_SignGenPanel, bpy.types.Panel):
    bl_idname = "SIGNGEN_PT_violations"
    bl_label = "Violations"
    bl_parent_id = "SIGNGEN_PT_main"

    def draw_header(self, context: bpy.types.Context) -> None:
        count = len(context.scene.signgen.violations)
        self.layout.label(text=f"({count})" if count else "")

    def draw(self, context: bpy.types.Context) -> None:
        settings = context.scene.signgen
        layout = self.layout
        layout.template_list("SIGNGEN_UL_violations", "", settings, "violations",
                             settings, "violation_index", rows=4)
        if 0 <= settings.violation_index < len(settings.violations):
            item = settings.violations[settings.violation_index]
            layer = f"{item.layer}, " if item.layer else ""
            layout.label(text=f"{layer}bone {item.bone or '(none)'}: {item.detail}, "
                              f"peak {item.peak:.3g}")
        layout.operator("signgen.clear_highlights", icon='BRUSH_DATA')


CLASSES = (SIGNGEN_PT_main, SIGNGEN_PT_input, SIGNGEN_PT_target, SIGNGEN_PT_options,
           SIGNGEN_PT_violations)
