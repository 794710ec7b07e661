"""Headless renders of a take: a camera that frames the signer's upper body automatically
(app.blender.framing), and PNG frames or a movie with Workbench (default) or Cycles."""
from __future__ import annotations

import os

import bpy


def frame_upper_body(scene: bpy.types.Scene, obj: bpy.types.Object, bone_map: dict[str, str],
                     frames: list[int], margin: float = 1.08,
                     perspective: bool = True) -> bpy.types.Object:
    """The scene camera framing the character's upper body and hands over `frames`
    (app.blender.framing: its evaluated skinned meshes, else its bones; perspective by
    default)."""
    from .framing import frame_character
    return frame_character(scene, obj, bone_map, frames, margin=margin, perspective=perspective)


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
        if scene.world is None:  # a flat light background instead of black
            scene.world = bpy.data.worlds.new("SignGen World")
            scene.world.color = (0.10, 0.13, 0.20)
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
