"""The violations list: one row per merged KALS violation (core.violations), worst first;
clicking a row jumps to it. A row shows the rule (icon), the bone's short name and the frames;
rows of the source layer are drawn dimmed. Everything else is in the tooltip (hover the bone)
and in the detail box under the list."""
from __future__ import annotations

import bpy

from ..core.violations import format_frames

RULE_ICONS = {"bone_length": 'BONE_DATA', "joint_angle": 'CON_ROTLIMIT',
              "symmetry": 'MOD_MIRROR', "torso": 'MOD_PHYSICS'}
ROW_SPLIT = 0.6  # bone | frames


def row_texts(item: bpy.types.PropertyGroup) -> tuple[str, str]:
    """(bone, frames) as a row shows them."""
    label = item.label or item.joint.replace("_", " ")
    return label, format_frames(item.frame_start, item.frame_end)


def item_visible(item: bpy.types.PropertyGroup, settings: bpy.types.PropertyGroup,
                 name_filter: str = "") -> bool:
    """The layer / rule / minimum-severity filter of the panel, plus the list's name filter."""
    if settings.violation_layer != 'ALL' and item.layer != settings.violation_layer:
        return False
    if settings.violation_rule != 'ALL' and item.rule != settings.violation_rule:
        return False
    if item.score < settings.violation_min_score - 1e-9:
        return False
    if name_filter:
        hay = f"{item.layer} {item.rule} {item.joint} {item.bone} {item.label} " \
              f"{item.joints_text}".lower()
        return name_filter.lower() in hay
    return True


class SIGNGEN_UL_violations(bpy.types.UIList):
    """Rule, bone and frames of every KALS violation of the last take, worst first"""

    bl_idname = "SIGNGEN_UL_violations"

    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_prop,
                  index=0, _flt_flag=0) -> None:
        icon = RULE_ICONS.get(item.rule, 'ERROR')
        if self.layout_type in {'DEFAULT', 'COMPACT'}:
            label, frames = row_texts(item)
            split = layout.split(factor=ROW_SPLIT, align=True)
            split.active = item.layer != "source"  # the rig layer is what the animator edits
            # An operator button only for its tooltip (the row in words); clicking it jumps.
            op = split.operator("signgen.jump_to_violation", text=label, icon=icon, emboss=False)
            op.index = index
            right = split.row(align=True)
            right.alignment = 'RIGHT'
            right.label(text=frames)
        else:
            layout.alignment = 'CENTER'
            layout.label(text="", icon=icon)

    def filter_items(self, _context, data, propname):
        items = getattr(data, propname)
        name = self.filter_name or ""
        flags = [self.bitflag_filter_item if item_visible(it, data, name) else 0 for it in items]
        return flags, []  # the collection is already sorted worst first


CLASSES = (SIGNGEN_UL_violations,)
