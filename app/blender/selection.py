"""Pointing the animator at a place in a take: the playhead to a frame, one bone selected."""
from __future__ import annotations

import bpy


def select_bone(obj: bpy.types.Object, bone_name: str) -> bool:
    """Make `bone_name` the only selected, active bone of `obj` (Blender 5.0 selects pose bones,
    4.2 selects bones). Returns False when the rig has no such bone."""
    bone = obj.data.bones.get(bone_name)
    if bone is None:
        return False
    for pose_bone in obj.pose.bones:
        if hasattr(pose_bone, "select"):
            pose_bone.select = pose_bone.name == bone_name
        else:
            obj.data.bones[pose_bone.name].select = pose_bone.name == bone_name
    obj.data.bones.active = bone
    return True


def focus(scene: bpy.types.Scene, frame: int, rig_name: str, bone_name: str) -> None:
    """Jump to `frame` and select `bone_name` of armature `rig_name` (when it has one)."""
    scene.frame_set(frame)
    obj = bpy.data.objects.get(rig_name)
    if obj is not None and obj.type == 'ARMATURE' and bone_name:
        select_bone(obj, bone_name)
