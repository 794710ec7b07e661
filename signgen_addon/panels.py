"""3D Viewport > Sidebar > SignGen: input, target rig, options, actions and the violations list."""
from __future__ import annotations

import bpy

from ..core.violations import (RULE_LABELS, RULE_SHORT, UNIT_NAMES, format_frames,
                               format_severity)
from .properties import AUTO_PRESET
from .ui_lists import RULE_ICONS, item_visible
from .ui_text import wrapped_label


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
        # Status: long text is wrapped into rows at the sidebar's width, never cut.
        if settings.keypoints_label:
            wrapped_label(layout, context, f"Keypoints: {settings.keypoints_label}", 'INFO')
        if settings.plan_words:
            wrapped_label(layout, context, settings.plan_words, 'SORTALPHA')
        if settings.last_action:
            wrapped_label(layout, context, f"Take: {settings.last_action}", 'ACTION')
            if settings.last_kvr >= 0:
                row = layout.row()
                row.label(text=f"KVR {settings.last_kvr:.0%}", icon='BONE_DATA')
                if settings.last_kvr_source >= 0 and settings.last_kvr_rig >= 0:
                    row.label(text=f"src {settings.last_kvr_source:.0%} "
                                   f"rig {settings.last_kvr_rig:.0%}")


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
        layout.prop(settings, "arm_mode")
        row = layout.row(align=True)
        row.operator("signgen.detect_rig", icon='VIEWZOOM')
        if settings.target_rig is not None and not settings.detected_preset \
                and settings.detection_message:
            wrapped_label(layout, context, settings.detection_message, 'ERROR')
        if settings.detected_preset:
            box = layout.box()
            wrapped_label(box, context, f"Detected: {settings.detected_preset}", 'CHECKMARK',
                          inset=BOX_INSET)
            if settings.detection_message:
                wrapped_label(box, context, settings.detection_message, inset=BOX_INSET)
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
        items = settings.violations
        # One summary row per rule: count and worst severity (in the rule's unit).
        if len(items):
            col = layout.column(align=True)
            for rule, count, worst, unit in _rule_summary(items):
                row = col.row(align=True)  # labels get their own widths while they fit
                row.label(text=f"{RULE_SHORT.get(rule, rule)} {count}",
                          icon=RULE_ICONS.get(rule, 'ERROR'))
                row.label(text=f"max {format_severity(worst, unit)}")
        row = layout.row(align=True)
        row.prop(settings, "violation_layer", text="")
        row.prop(settings, "violation_rule", text="")
        layout.prop(settings, "violation_min_score", slider=False)
        layout.template_list("SIGNGEN_UL_violations", "", settings, "violations",
                             settings, "violation_index", rows=5)
        shown = sum(item_visible(it, settings) for it in items)
        if shown < len(items):
            layout.label(text=f"{shown} of {len(items)} shown", icon='FILTER')
        if 0 <= settings.violation_index < len(items):
            _detail_box(layout, context, items[settings.violation_index])
        layout.operator("signgen.clear_highlights", icon='BRUSH_DATA')


def _rule_summary(items) -> list[tuple[str, int, float, str]]:
    """(rule, rows, worst severity, unit) per rule, worst rule first (by score)."""
    by_rule: dict[str, list] = {}
    for item in items:
        by_rule.setdefault(item.rule, []).append(item)
    out = [(rule, len(rows), max(r.severity for r in rows), rows[0].unit,
            max(r.score for r in rows)) for rule, rows in by_rule.items()]
    out.sort(key=lambda r: -r[4])
    return [r[:4] for r in out]


BOX_INSET = 12.0  # px a box's contents are narrower than the panel


def _detail_box(layout, context, item) -> None:
    """Everything about the selected row, wrapped to the sidebar's width."""
    box = layout.box()
    col = box.column(align=True)
    col.label(text=RULE_LABELS.get(item.rule, item.rule), icon=RULE_ICONS.get(item.rule, 'ERROR'))
    col.label(text=f"Layer: {item.layer or 'source'}")
    wrapped_label(col, context, f"Bone: {item.bone or '(none)'}", inset=BOX_INSET)
    frames = item.frame_end - item.frame_start + 1
    col.label(text=f"Frames {format_frames(item.frame_start, item.frame_end)} ({frames})")
    col.label(text=f"Severity {format_severity(item.severity, item.unit)}")
    if item.unit in UNIT_NAMES:
        wrapped_label(col, context, f"({UNIT_NAMES[item.unit]} past the limit)",
                      inset=BOX_INSET)
    if item.detail:
        wrapped_label(col, context, item.detail, inset=BOX_INSET)
    if item.joints_text:
        wrapped_label(col, context, f"Joints: {item.joints_text}", inset=BOX_INSET)


CLASSES = (SIGNGEN_PT_main, SIGNGEN_PT_input, SIGNGEN_PT_target, SIGNGEN_PT_options,
           SIGNGEN_PT_violations)
