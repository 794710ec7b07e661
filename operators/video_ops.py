"""Import a video: the operator reads its options, drives the progress bar, writes the panel's
fields and reports; the work (MediaPipe Holistic -> keypoints + a holistic `.pose`) is
`app.video_import`, which the batch's `--video` uses too."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, StringProperty

from ..app.video_import import hands_summary, holistic_pose_path, import_video_file
from .common import SignGenOperatorMixin
from .io_ops import bake_target, place_clip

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
        obj, options = bake_target(context, self.bake)  # refused before the slow tracking
        folder = bpy.path.abspath(self.pose_folder) if self.pose_folder else (
            os.path.dirname(bpy.data.filepath) if bpy.data.filepath else "")
        pose_out = holistic_pose_path(path, folder) if path else None
        seq = import_video_file(path, pose_out, progress=lambda v: progress(0.7 * v))
        name = os.path.basename(path)
        seq, baked = place_clip(self, context, seq, name, obj, options,
                                lambda v: progress(0.7 + 0.3 * v))
        msg = (f"Imported {name}: {seq.num_frames} frames at {seq.fps:g} fps, "
               f"{hands_summary(seq)}; landmarks in {pose_out}{baked}")
        self.report({'INFO'}, msg)
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_import_video,)
