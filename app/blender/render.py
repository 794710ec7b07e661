"""Headless renders of a take: a camera that frames the signer's upper body automatically, and
PNG frames or a movie with Workbench (default) or Cycles."""
from __future__ import annotations

import os

import bpy
import numpy as np
from mathutils import Vector

# Roles whose bones bound the signing space: head, shoulders, arms and hands.
_FRAMING_ROLES = ("head", "neck", "left_shoulder", "right_shoulder", "left_upper_arm",
                  "right_upper_arm", "left_forearm", "right_forearm", "left_hand", "right_hand")


def _bone_points(obj: bpy.types.Object, bones: list[str]) -> np.ndarray:
    points = []
    for name in bones:
        pb = obj.pose.bones.get(name)
        if pb is not None:
            points.append(obj.matrix_world @ pb.head)
            points.append(obj.matrix_world @ pb.tail)
    return np.array(points, dtype=np.float64).reshape(-1, 3)


def frame_upper_body(scene: bpy.types.Scene, obj: bpy.types.Object, bone_map: dict[str, str],
                     frames: list[int], margin: float = 1.15) -> bpy.types.Object:
    """Add (or reuse) an orthographic camera in front of the rig that keeps the head, arms and
    hands of every frame in `frames` in view; makes it the scene camera."""
    names = [bone_map[r] for r in _FRAMING_ROLES if r in bone_map]
    if not names:
        raise ValueError(f"rig {obj.name!r}: no head/arm bones to frame")
    current = scene.frame_current
    samples = []
    for frame in frames:
        scene.frame_set(frame)
        samples.append(_bone_points(obj, names))
    scene.frame_set(current)
    points = np.concatenate(samples)
    left = [bone_map.get("left_upper_arm"), bone_map.get("right_upper_arm")]
    if all(left):
        lateral = (obj.matrix_world @ obj.pose.bones[left[0]].head) - \
                  (obj.matrix_world @ obj.pose.bones[left[1]].head)
    else:
        lateral = obj.matrix_world.to_3x3() @ Vector((1.0, 0.0, 0.0))
    up = Vector((0.0, 0.0, 1.0))
    lateral = (lateral - up * lateral.dot(up)).normalized()
    forward = lateral.cross(up).normalized()  # the signer faces this way (left x up)
    lat, upv, fwd = (np.array(v) for v in (lateral, up, forward))
    u, v, w = points @ lat, points @ upv, points @ fwd
    center = lat * (u.min() + u.max()) / 2 + upv * (v.min() + v.max()) / 2 + fwd * w.mean()
    width, height = u.max() - u.min(), v.max() - v.min()
    aspect = scene.render.resolution_x / scene.render.resolution_y
    cam_data = bpy.data.cameras.new("SignGen Camera")
    cam_data.type = 'ORTHO'
    # Ortho scale spans the longer side of the frame (sensor fit AUTO).
    scale = max(width, height * aspect) if aspect >= 1 else max(height, width / aspect)
    cam_data.ortho_scale = float(scale * margin)
    cam_data.clip_end = 100.0
    camera = bpy.data.objects.new("SignGen Camera", cam_data)
    scene.collection.objects.link(camera)
    distance = 5.0 + float(w.max() - w.min())
    camera.location = Vector(center) + forward * distance
    camera.rotation_euler = (-forward).to_track_quat('-Z', 'Y').to_euler()
    scene.camera = camera
    return camera


def setup_render(scene: bpy.types.Scene, engine: str = "workbench",
                 resolution: tuple[int, int] = (480, 360), samples: int = 16) -> None:
    render = scene.render
    render.resolution_x, render.resolution_y = resolution
    render.resolution_percentage = 100
    if engine == "cycles":
        render.engine = 'CYCLES'
        scene.cycles.samples = samples
        scene.cycles.device = 'CPU'
        if scene.world is None:
            scene.world = bpy.data.worlds.new("SignGen World")
        if not any(o.type == 'LIGHT' for o in scene.objects):
            light = bpy.data.objects.new("SignGen Light", bpy.data.lights.new("SignGen Sun", 'SUN'))
            light.rotation_euler = (0.8, 0.2, 0.4)
            scene.collection.objects.link(light)
    else:
        render.engine = 'BLENDER_WORKBENCH'
        shading = scene.display.shading
        shading.light = 'STUDIO'
        shading.color_type = 'MATERIAL'  # shows the red violation markers
    render.film_transparent = False


def render_frames(scene: bpy.types.Scene, frames: list[int], folder: str) -> list[str]:
    """Render `frames` as PNGs into `folder` (each written to a temporary name, then renamed)."""
    os.makedirs(folder, exist_ok=True)
    settings = scene.render.image_settings
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = 'IMAGE'
    settings.file_format = 'PNG'
    written = []
    for frame in frames:
        scene.frame_set(frame)
        final = os.path.join(folder, f"frame_{frame:04d}.png")
        tmp = os.path.join(folder, f".frame_{frame:04d}.tmp.png")
        scene.render.filepath = tmp
        bpy.ops.render.render(write_still=True)
        os.replace(tmp, final)
        written.append(final)
    return written


def render_movie(scene: bpy.types.Scene, path: str) -> str:
    """Render the scene's frame range as an MPEG-4 (H.264) movie to `path`."""
    settings = scene.render.image_settings
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = 'VIDEO'
    settings.file_format = 'FFMPEG'
    scene.render.ffmpeg.format = 'MPEG4'
    scene.render.ffmpeg.codec = 'H264'
    scene.render.use_file_extension = False
    tmp = os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".tmp.mp4")
    scene.render.filepath = tmp
    bpy.ops.render.render(animation=True)
    os.replace(tmp, path)
    return path
