"""Import keypoints (.pose, .skels, OpenPose JSON folder, .npz, MediaPipe landmark .json) and
export the take (app.export: BVH / glTF through Blender's exporters, .pose / .npz keypoints)."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ..app.blender.preview import build_preview
from ..app.errors import SignGenError
from ..app.export import RIG_FORMATS, SUFFIX, export_take
from ..app.keypoints import load_keypoint_file, store_sequence
from ..app.take import match_rig, retarget_and_bake, scene_fps
from .common import (SignGenOperatorMixin, report_warnings, settings_of, show_take, take_options,
                     target_of)


class SIGNGEN_OT_import_keypoints(SignGenOperatorMixin, bpy.types.Operator):
    """Import a keypoint clip (.pose, .skels, .npz, MediaPipe landmark .json, or an OpenPose
    JSON folder)"""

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
        obj, options = bake_target(context, self.bake)
        seq, count = load_keypoint_file(path, self.clip_index)
        progress(0.3)
        name = os.path.basename(path.rstrip("/\\"))
        clip = f" clip {self.clip_index + 1}/{count}" if count > 1 else ""
        seq, baked = place_clip(self, context, seq, f"{name}{clip}", obj, options,
                                lambda v: progress(0.3 + 0.6 * v))
        msg = f"Imported {name}{clip}: {seq.num_frames} frames at {seq.fps:g} fps{baked}"
        self.report({'INFO'}, msg)
        return {'FINISHED'}


def bake_target(context: bpy.types.Context, bake: bool) -> tuple:
    """(the rig an importer will bake onto or None, the take's options). A rig SignGen cannot
    drive is refused here, before the importer reads, tracks or changes anything."""
    obj = target_of(context) if bake else None
    options = take_options(context)
    if obj is not None:
        match_rig(obj, options.preset, options.default_preset)
    return obj, options


def place_clip(operator: bpy.types.Operator, context: bpy.types.Context, seq, label: str,
               obj, options, progress) -> tuple:
    """An imported clip into the scene, the same way for every importer: at the panel's speed,
    baked onto `obj` (when given) FIRST, because a bake undoes itself when it fails, so the
    stored clip and the preview are replaced only once the take exists; then stored, labelled
    and previewed. Returns the clip as placed (at the panel's speed) and the message's tail
    (", baked as ..." or "")."""
    settings = settings_of(context)
    if abs(settings.speed - 1.0) > 1e-6:  # a faster clip is the same frames at a higher rate
        seq = seq.copy(fps=seq.fps * settings.speed)
    tail = ""
    if obj is not None:
        take = retarget_and_bake(context, obj, seq, options, progress=progress)
        show_take(settings, take)
        report_warnings(operator, take)
        tail = f", baked as '{take.action.name}'"
    store_sequence(context.scene, seq)
    settings.keypoints_label = f"{label} ({seq.num_frames} frames, {seq.duration_s:.1f} s)"
    settings.plan_words = ""
    if operator.preview:
        build_preview(context.scene, seq, settings.start_frame,
                      scene_fps(context.scene) / seq.fps)
    return seq, tail


EXPORT_FORMATS = (
    ('BVH', "BVH (rig)", "The target rig's baked take, by Blender's BVH exporter", 0),
    ('GLB', "glTF Binary (rig)", "The target rig and its meshes with the take, by Blender's "
     "glTF exporter", 1),
    ('POSE', "pose-format (keypoints)", "The 50-joint keypoints as a .pose file", 2),
    ('NPZ', "NumPy (keypoints)", "The 50-joint keypoints as an .npz file", 3),
)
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
        obj = target_of(context) if self.export_format in RIG_FORMATS else None
        path = export_take(context, self.export_format, bpy.path.abspath(self.filepath), obj)
        self.report({'INFO'}, f"Exported {path}")
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_import_keypoints, SIGNGEN_OT_export)
