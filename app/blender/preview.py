"""The preview skeleton: the 50 joints as animated empties joined by a wire mesh (one hook per
joint), so a generated or imported clip can be watched before it is put on a rig."""
from __future__ import annotations

import bpy
import numpy as np

from ...core.sequence import KeypointSequence
from ...core.skeleton import BONES, JOINT_NAMES, NUM_JOINTS, canonical_to_blender

PREVIEW_TAG = "signgen_preview"
COLLECTION_NAME = "SignGen Preview"
# Where the preview stands: beside a character at the origin, neck at a human's height;
# one canonical unit (a shoulder width) is 0.35 m.
PREVIEW_OFFSET = (1.0, 0.0, 1.45)
PREVIEW_SCALE = 0.35


def remove_preview(scene: bpy.types.Scene) -> int:
    """Delete every preview object (and its action and mesh); returns how many were removed."""
    objects = [o for o in bpy.data.objects if o.get(PREVIEW_TAG)]
    actions = {o.animation_data.action for o in objects
               if o.animation_data is not None and o.animation_data.action is not None}
    meshes = {o.data for o in objects if o.type == 'MESH'}
    for obj in objects:
        bpy.data.objects.remove(obj, do_unlink=True)
    for action in actions:
        if action.users == 0:
            bpy.data.actions.remove(action)
    for mesh in meshes:
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    coll = bpy.data.collections.get(COLLECTION_NAME)
    if coll is not None and not coll.objects:
        bpy.data.collections.remove(coll)
    return len(objects)


def _collection(scene: bpy.types.Scene) -> bpy.types.Collection:
    coll = bpy.data.collections.get(COLLECTION_NAME)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION_NAME)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def _keyframe_locations(empties: list[bpy.types.Object], points: np.ndarray,
                        frames: np.ndarray) -> bpy.types.Action:
    """One action for all joints (a slot per empty on 4.4+; one action each on 4.2)."""
    from . import actions as act
    action = bpy.data.actions.new("SignGen preview")
    if act.has_slotted_actions():
        strip = action.layers.new("Layer").strips.new(type='KEYFRAME')
        for j, empty in enumerate(empties):
            slot = action.slots.new(id_type='OBJECT', name=empty.name)
            bag = strip.channelbags.new(slot)
            for k in range(3):
                act.write_keys(bag.fcurves.new("location", index=k), frames, points[:, j, k])
            act.assign_action(empty, action, slot)
        return action
    for j, empty in enumerate(empties):  # Blender 4.2/4.3: legacy actions, one per object
        own = action if j == 0 else bpy.data.actions.new(f"SignGen preview {empty.name}")
        for k in range(3):
            act.write_keys(own.fcurves.new("location", index=k), frames, points[:, j, k])
        act.assign_action(empty, own)
    return action


def build_preview(scene: bpy.types.Scene, seq: KeypointSequence, start_frame: int,
                  frame_scale: float = 1.0) -> bpy.types.Object:
    """Replace the preview with one for `seq`; returns its root empty.

    frame_scale: scene frames per clip frame (scene fps / clip fps).
    """
    remove_preview(scene)
    coll = _collection(scene)
    root = bpy.data.objects.new("SignGen Preview", None)
    root.empty_display_type = 'PLAIN_AXES'
    root.location = PREVIEW_OFFSET
    root.scale = (PREVIEW_SCALE,) * 3
    root[PREVIEW_TAG] = True
    coll.objects.link(root)

    # Missing joints hold their last seen position instead of jumping to placeholder zeros.
    joints = seq.joints.astype(np.float64).copy()
    mask = seq.mask
    for j in range(NUM_JOINTS):
        seen = np.flatnonzero(mask[:, j])
        if seen.size and seen.size < len(joints):
            fill = np.interp(np.arange(len(joints)), seen, np.arange(seen.size)).astype(int)
            joints[:, j] = joints[seen[np.clip(fill, 0, seen.size - 1)], j]
    points = canonical_to_blender(joints)
    frames = start_frame + np.arange(len(points)) * frame_scale

    empties = []
    for j, name in enumerate(JOINT_NAMES):
        empty = bpy.data.objects.new(f"SGN {name}", None)
        empty.empty_display_type = 'SPHERE'
        empty.empty_display_size = 0.05 if "_hand_" in name else 0.09
        empty.parent = root
        empty[PREVIEW_TAG] = True
        coll.objects.link(empty)
        empties.append(empty)
    _keyframe_locations(empties, points, frames)

    mesh = bpy.data.meshes.new("SignGen Preview bones")
    mesh.from_pydata([(0.0, 0.0, 0.0)] * NUM_JOINTS, list(BONES), [])
    wire = bpy.data.objects.new("SignGen Preview bones", mesh)
    wire.parent = root
    wire[PREVIEW_TAG] = True
    coll.objects.link(wire)
    for j, empty in enumerate(empties):
        # A vertex at the mesh origin with an identity hook inverse sits exactly on its empty.
        hook = wire.modifiers.new(f"hook {j}", 'HOOK')
        hook.object = empty
        hook.vertex_indices_set([j])
    root["signgen_frames"] = int(len(points))
    root["signgen_text"] = seq.text
    scene.frame_set(scene.frame_current)
    return root
