"""Import a video: MediaPipe Holistic -> keypoints (+ a holistic `.pose` beside the outputs),
then preview and optionally retarget + bake like any keypoint file.

`import_video_file` is the one UI-free entry (the batch's `--video` uses it too); the operator
only reads its options, drives the progress bar and reports.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import bpy
from bpy.props import BoolProperty, StringProperty

from .common import SignGenOperatorMixin, settings_of, take_options, target_of
from .pipeline import SignGenError, retarget_and_bake, scene_fps, store_sequence

VIDEO_GLOB = "*.mp4;*.mov;*.avi;*.mkv;*.webm;*.m4v;*.mpg;*.mpeg;*.wmv"


def holistic_pose_path(video: str, folder: str = "") -> Path:
    """Where the Holistic landmarks are kept: `<folder>/<video stem>_holistic.pose`."""
    return Path(folder or os.path.dirname(os.path.abspath(video))) / \
        f"{Path(video).stem}_holistic.pose"


def import_video_file(path: str, pose_out: str | Path | None,
                      progress: Callable[[float], None] | None = None) -> Any:
    """The video's KeypointSequence (gaps up to 10 frames filled, longer ones left masked for the
    retarget's missing-data policy). KeypointError -> SignGenError naming the file."""
    from ..core.io import load_keypoints
    from ..core.sequence import KeypointError
    if not path or not os.path.isfile(path):
        raise SignGenError(f"Video file not found: {path or '(none given)'}")

    def frames_done(done: int, total: int) -> None:
        if progress is not None and total:
            progress(min(done / total, 1.0))

    try:
        return load_keypoints(path, progress=frames_done, pose_out=pose_out)[0]
    except KeypointError as exc:
        raise SignGenError(str(exc)) from exc


def hands_summary(seq: Any) -> str:
    share = seq.meta.get("hand_detected", {})
    if not share:
        return ""
    return (f"hands found in {share['left']:.0%} (left) / {share['right']:.0%} (right) of the "
            f"frames; missing hands follow the retarget's gap policy")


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
        speed = settings_of(context).speed
        if abs(speed - 1.0) > 1e-6:
            seq = seq.copy(fps=seq.fps * speed)
        name = os.path.basename(path)
        store_sequence(context.scene, seq,
                       f"{name} ({seq.num_frames} frames, {seq.duration_s:.1f} s)")
        settings_of(context).plan_words = ""
        if self.preview:
            from .preview import build_preview
            build_preview(context.scene, seq, settings_of(context).start_frame,
                          scene_fps(context.scene) / seq.fps)
        msg = (f"Imported {name}: {seq.num_frames} frames at {seq.fps:g} fps, "
               f"{hands_summary(seq)}; landmarks in {pose_out}")
        if obj is not None:
            take = retarget_and_bake(context, obj, seq, take_options(context),
                                     progress=lambda v: progress(0.7 + 0.3 * v))
            msg += f", baked as '{take.action.name}'"
        self.report({'INFO'}, msg)
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_import_video,)
