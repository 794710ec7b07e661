"""Import a video: the operator reads its options, drives the progress bar, writes the panel's
fields and reports; the work (MediaPipe Holistic -> keypoints + a holistic `.pose`) is
`app.video_import`, which the batch's `--video` uses too."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, StringProperty

from ..app.blender.preview import build_preview
from ..app.keypoints import store_sequence
from ..app.take import retarget_and_bake, scene_fps
from ..app.video_import import hands_summary, holistic_pose_path, import_video_file
from .common import SignGenOperatorMixin, settings_of, show_take, take_options, target_of

VIDEO_GLOB = "*.mp4;*.mov;*.avi;*.mkv;*.webm;*.m4v;*.mpg;*.mpeg;*.wmv"


class SIGNGEN_OT_import_video(SignGenOperatorMixin, bpy.types.Operator):
    """Track a signer in a video with MediaPipe Holistic and import the keypoints"""

    bl_idname = "signgen.import_video"
    bl_label = "Import Video"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(subtype='FILE_PATH', options={'SKIP_SAVE'})
    filter_glob: StringProperty(default=VIDEO_GLOB, options={'HIDDEN'})
    pose_folder: StringProperty(
        name="Landmarks Folder", subtype='DIR_PATH', default="",
        description="Where <video>_holistic.pose is written; empty = beside the .blend when "
        "saved, else beside the video")
    preview: BoolProperty(name="Preview Skeleton", default=True,
                          description="Show the clip as an animated skeleton")
    bake: BoolProperty(name="Retarget & Bake", default=False,
                       description="Bake the clip onto the target rig right away")

    def invoke(self, context, _event) -> set[str]:
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def run(self, context, progress) -> set[str]:
        path = bpy.path.abspath(self.filepath) if self.filepath else ""
        obj = target_of(context) if self.bake else None  # check the rig before any change
        folder = bpy.path.abspath(self.pose_folder) if self.pose_folder else (
            os.path.dirname(bpy.data.filepath) if bpy.data.filepath else "")
        pose_out = holistic_pose_path(path, folder) if path else None
        seq = import_video_file(path, pose_out, progress=lambda v: progress(0.7 * v))
        settings = settings_of(context)
        if abs(settings.speed - 1.0) > 1e-6:  # a faster clip is the same frames at a higher rate
            seq = seq.copy(fps=seq.fps * settings.speed)
        name = os.path.basename(path)
        store_sequence(context.scene, seq)
        settings.keypoints_label = f"{name} ({seq.num_frames} frames, {seq.duration_s:.1f} s)"
        settings.plan_words = ""
        if self.preview:
            build_preview(context.scene, seq, settings.start_frame,
                          scene_fps(context.scene) / seq.fps)
        msg = (f"Imported {name}: {seq.num_frames} frames at {seq.fps:g} fps, "
               f"{hands_summary(seq)}; landmarks in {pose_out}")
        if obj is not None:
            take = retarget_and_bake(context, obj, seq, take_options(context),
                                     progress=lambda v: progress(0.7 + 0.3 * v))
            show_take(settings, take)
            msg += f", baked as '{take.action.name}'"
        self.report({'INFO'}, msg)
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_import_video,)
