"""Writing a take out: the rig's take through Blender's BVH / glTF exporters, the stored
keypoints as .pose / .npz through core.io."""
from __future__ import annotations

import os

import bpy

from ..core.io import save_keypoints
from .errors import SignGenError
from .keypoints import stored_sequence
from .blender import actions as act

RIG_FORMATS = ('BVH', 'GLB')
SUFFIX = {'BVH': ".bvh", 'GLB': ".glb", 'POSE': ".pose", 'NPZ': ".npz"}


def export_rig_bvh(context: bpy.types.Context, obj: bpy.types.Object, path: str) -> None:
    scene = context.scene
    with context.temp_override(active_object=obj, object=obj, selected_objects=[obj]):
        result = bpy.ops.export_anim.bvh(filepath=path, frame_start=scene.frame_start,
                                         frame_end=scene.frame_end, root_transform_only=False)
    if 'FINISHED' not in result:
        raise SignGenError(f"Blender's BVH exporter did not finish writing {path}")


def export_rig_gltf(context: bpy.types.Context, obj: bpy.types.Object, path: str) -> None:
    """The rig, the meshes it deforms, and its active action, as one .glb."""
    objects = [obj] + [o for o in context.scene.objects if o.type == 'MESH' and (
        o.parent == obj or any(m.type == 'ARMATURE' and m.object == obj for m in o.modifiers))]
    selected = [o for o in context.view_layer.objects if o.select_get()]
    active = context.view_layer.objects.active
    try:
        for o in selected:
            o.select_set(False)
        for o in objects:
            o.select_set(True)
        context.view_layer.objects.active = obj
        result = bpy.ops.export_scene.gltf(filepath=path, export_format='GLB',
                                           use_selection=True, export_animations=True,
                                           export_animation_mode='ACTIVE_ACTIONS')
    finally:
        for o in objects:
            o.select_set(False)
        for o in selected:
            o.select_set(True)
        context.view_layer.objects.active = active
    if 'FINISHED' not in result:
        raise SignGenError(f"Blender's glTF exporter did not finish writing {path}")


def export_take(context: bpy.types.Context, fmt: str, path: str,
                obj: bpy.types.Object | None = None) -> str:
    """Write the take of rig `obj` (BVH, GLB) or the scene's stored keypoints (POSE, NPZ) as
    `fmt` to `path` (suffix added); returns the path."""
    if not path.lower().endswith(SUFFIX[fmt]):
        path += SUFFIX[fmt]
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:  # a file where a folder should be, no permission ...
        raise SignGenError(f"Cannot export to {path}: {exc.strerror or exc} ({folder})") from exc
    if fmt in ('POSE', 'NPZ'):
        seq = stored_sequence(context.scene)
        if seq is None:
            raise SignGenError("No keypoints to export: Generate a sentence or Import keypoints "
                               "first")
        save_keypoints(seq, path)
        return path
    if obj is None:
        raise SignGenError(f"Exporting {fmt} needs the rig whose take to write")
    anim = obj.animation_data
    strip = _nla_take(obj) if anim is not None and anim.action is None else None
    if anim is None or (anim.action is None and strip is None):
        raise SignGenError(f"'{obj.name}' has no active take to export: Sign or Retarget & Bake "
                           "first")
    if fmt == 'BVH' or strip is None:  # BVH samples the evaluated pose, NLA included
        (export_rig_bvh if fmt == 'BVH' else export_rig_gltf)(context, obj, path)
        return path
    # glTF writes the active action: lend it the take that plays from the NLA strip.
    act.assign_action(obj, strip.action, getattr(strip, "action_slot", None))
    try:
        export_rig_gltf(context, obj, path)
    finally:
        anim.action = None
    return path


def _nla_take(obj: bpy.types.Object) -> bpy.types.NlaStrip | None:
    """The strip of the newest unmuted 'SignGen take' NLA track (an NLA-mode take)."""
    for track in reversed(obj.animation_data.nla_tracks):
        if track.name.startswith("SignGen take") and not track.mute and len(track.strips):
            return track.strips[len(track.strips) - 1]
    return None
