"""Import keypoints (.pose, .skels, OpenPose JSON folder, .npz) and export the take
(BVH / glTF through Blender's exporters, .pose / .npz keypoints through core.io)."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from .common import (SignGenOperatorMixin, report_warnings, settings_of, take_options,
                     target_of)
from ..app.take import (SignGenError, load_keypoint_file, match_rig, retarget_and_bake,
                        scene_fps, store_sequence, stored_sequence)


class SIGNGEN_OT_import_keypoints(SignGenOperatorMixin, bpy.types.Operator):
    """Import a keypoint clip (.pose, .skels, .npz, or an OpenPose JSON folder)"""

    bl_idname = "signgen.import_keypoints"
    bl_label = "Import Keypoints"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(subtype='FILE_PATH', options={'SKIP_SAVE'})
    directory: StringProperty(subtype='DIR_PATH', options={'SKIP_SAVE'})
    filter_glob: StringProperty(default="*.pose;*.skels;*.json;*.npz", options={'HIDDEN'})
    filter_folder: BoolProperty(default=True, options={'HIDDEN'})
    clip_index: IntProperty(name="Clip", default=0, min=0,
                            description="Which clip of a multi-clip file (.skels: the line)")
    preview: BoolProperty(name="Preview Skeleton", default=True,
                          description="Show the clip as an animated skeleton")
    bake: BoolProperty(name="Retarget & Bake", default=False,
                       description="Bake the clip onto the target rig right away")

    def invoke(self, context, _event) -> set[str]:
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def run(self, context, progress) -> set[str]:
        path = bpy.path.abspath(self.filepath) if self.filepath else ""
        if not path or os.path.isdir(path) or (not os.path.exists(path) and self.directory):
            path = bpy.path.abspath(self.directory) if self.directory else path
        path = path.rstrip("/\\") or path
        obj = target_of(context) if self.bake else None  # check the rig before any change
        options = take_options(context)
        if obj is not None:  # a rig SignGen cannot drive is refused before anything changes
            match_rig(obj, options.preset, options.default_preset)
        seq, count = load_keypoint_file(path, self.clip_index)
        progress(0.3)
        speed = settings_of(context).speed
        if abs(speed - 1.0) > 1e-6:  # a faster clip is the same frames at a higher rate
            seq = seq.copy(fps=seq.fps * speed)
        name = os.path.basename(path.rstrip("/\\"))
        clip = f" clip {self.clip_index + 1}/{count}" if count > 1 else ""
        msg = f"Imported {name}{clip}: {seq.num_frames} frames at {seq.fps:g} fps"
        if obj is not None:
            # Bake first: it undoes itself when it fails, so the clip and preview are only
            # replaced once the take exists.
            take = retarget_and_bake(context, obj, seq, options,
                                     progress=lambda v: progress(0.3 + 0.6 * v))
            report_warnings(self, take)
            msg += f", baked as '{take.action.name}'"
        store_sequence(context.scene, seq,
                       f"{name}{clip} ({seq.num_frames} frames, {seq.duration_s:.1f} s)")
        settings_of(context).plan_words = ""
        if self.preview:
            from ..app.blender.preview import build_preview
            build_preview(context.scene, seq, settings_of(context).start_frame,
                          scene_fps(context.scene) / seq.fps)
        self.report({'INFO'}, msg)
        return {'FINISHED'}


EXPORT_FORMATS = (
    ('BVH', "BVH (rig)", "The target rig's baked take, by Blender's BVH exporter", 0),
    ('GLB', "glTF Binary (rig)", "The target rig and its meshes with the take, by Blender's "
     "glTF exporter", 1),
    ('POSE', "pose-format (keypoints)", "The 50-joint keypoints as a .pose file", 2),
    ('NPZ', "NumPy (keypoints)", "The 50-joint keypoints as an .npz file", 3),
)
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
    """Write the current take/keypoints as `fmt` to `path` (suffix added); returns the path."""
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
        from ..core.io import save_keypoints
        save_keypoints(seq, path)
        return path
    obj = obj or target_of(context)
    anim = obj.animation_data
    strip = _nla_take(obj) if anim is not None and anim.action is None else None
    if anim is None or (anim.action is None and strip is None):
        raise SignGenError(f"'{obj.name}' has no active take to export: Sign or Retarget & Bake "
                           "first")
    if fmt == 'BVH' or strip is None:  # BVH samples the evaluated pose, NLA included
        (export_rig_bvh if fmt == 'BVH' else export_rig_gltf)(context, obj, path)
        return path
    # glTF writes the active action: lend it the take that plays from the NLA strip.
    from ..app.blender import actions as act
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


class SIGNGEN_OT_export(SignGenOperatorMixin, bpy.types.Operator):
    """Export the take (BVH, glTF) or the keypoints (.pose, .npz)"""

    bl_idname = "signgen.export"
    bl_label = "Export"
    bl_options = {'REGISTER'}

    filepath: StringProperty(subtype='FILE_PATH', options={'SKIP_SAVE'})
    export_format: EnumProperty(name="Format", items=EXPORT_FORMATS, default='BVH')

    def invoke(self, context, _event) -> set[str]:
        if not self.filepath:
            base = bpy.path.display_name_sanitized(
                settings_of(context).last_action or "signgen_take")
            self.filepath = os.path.join(bpy.path.abspath("//") or os.path.expanduser("~"),
                                         base + SUFFIX[self.export_format])
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def run(self, context, progress) -> set[str]:
        if not self.filepath:
            raise SignGenError("No file to export to: set filepath")
        path = export_take(context, self.export_format, bpy.path.abspath(self.filepath))
        self.report({'INFO'}, f"Exported {path}")
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_import_keypoints, SIGNGEN_OT_export)
