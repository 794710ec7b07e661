"""The violations list: one row per KALS span; clicking a row jumps to it."""
from __future__ import annotations

import bpy

RULE_ICONS = {"bone_length": 'BONE_DATA', "joint_angle": 'CON_ROTLIMIT',
              "symmetry": 'MOD_MIRROR', "torso": 'MOD_PHYSICS'}


class SIGNGEN_UL_violations(bpy.types.UIList):
    """Rule, joint and frames of every KALS violation of the last take."""

    bl_idname = "SIGNGEN_UL_violations"

    def draw_item(self, _context, layout, _data, item, _icon, _active_data, _active_prop,
                  _index=0, _flt_flag=0) -> None:
        icon = RULE_ICONS.get(item.rule, 'ERROR')
        frames = (f"{item.frame_start}" if item.frame_start == item.frame_end
                  else f"{item.frame_start}-{item.frame_end}")
        if self.layout_type in {'DEFAULT', 'COMPACT'}:
            row = layout.row(align=True)
            rule = item.rule.replace("_", " ")
            row.label(text=f"{item.layer}: {rule}" if item.layer else rule, icon=icon)
            row.label(text=item.joint.replace("_", " "))
            row.label(text=frames)
        else:
            layout.alignment = 'CENTER'
            layout.label(text="", icon=icon)

    def filter_items(self, _context, data, propname):
        items = getattr(data, propname)
        flags = [self.bitflag_filter_item] * len(items)
        if self.filter_name:
            needle = self.filter_name.lower()
            flags = [self.bitflag_filter_item
                     if needle in f"{it.layer} {it.rule} {it.joint} {it.bone}".lower() else 0 for it in items]
        return flags, []


CLASSES = (SIGNGEN_UL_violations,)
