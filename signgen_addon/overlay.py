"""Viewport overlay: the joints and bones the KALS check flags on the current frame, drawn in red.

A POST_VIEW draw handler on the 3D viewport (gpu module). It reads what `highlight` set up: for
each highlighted rig, a bone whose keyed `signgen_kals` property is 1 on the current frame is
drawn as a red segment head -> tail with a dot on its head (the violating joint). Nothing is
registered in background mode (no viewport, no GPU context there).
"""
from __future__ import annotations

from typing import Any

import bpy

from ..app.blender import highlight as hl

COLOR = (1.0, 0.1, 0.1, 0.9)
POINT_SIZE = 10.0
LINE_WIDTH = 3.0

_handle: Any = None


def violating_segments(scene: Any, depsgraph: Any = None) -> list[tuple[tuple, tuple]]:
    """World-space (head, tail) of every highlighted bone violating on the scene's current
    frame, read from the evaluated rigs (so it follows the animation and constraints)."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    out = []
    for obj in scene.objects:
        if obj.type != "ARMATURE" or not hl.has_highlights(obj):
            continue
        evaluated = obj.evaluated_get(depsgraph)
        world = evaluated.matrix_world
        for bone in hl.highlighted_bones(obj):
            pose_bone = evaluated.pose.bones.get(bone)
            if pose_bone is None or float(pose_bone.get(hl.PROP, 0)) < 0.5:
                continue
            out.append((tuple(world @ pose_bone.head), tuple(world @ pose_bone.tail)))
    return out


def _draw() -> None:
    import gpu
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    if context.scene is None:
        return
    segments = violating_segments(context.scene, context.evaluated_depsgraph_get())
    if not segments:
        return
    heads = [h for h, _ in segments]
    lines = [p for seg in segments for p in seg]
    gpu.state.blend_set("ALPHA")
    gpu.state.depth_test_set("NONE")  # show violations through the mesh
    line_shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    region = context.region
    line_shader.uniform_float("viewportSize", (region.width, region.height))
    line_shader.uniform_float("lineWidth", LINE_WIDTH)
    line_shader.uniform_float("color", COLOR)
    batch_for_shader(line_shader, "LINES", {"pos": lines}).draw(line_shader)
    gpu.state.point_size_set(POINT_SIZE)
    try:  # 4.x builds without the point shader draw points with UNIFORM_COLOR
        point_shader = gpu.shader.from_builtin("POINT_UNIFORM_COLOR")
    except ValueError:
        point_shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    point_shader.uniform_float("color", COLOR)
    try:
        point_shader.uniform_float("size", POINT_SIZE)  # 5.0's point shader sizes by uniform
    except ValueError:
        pass
    batch_for_shader(point_shader, "POINTS", {"pos": heads}).draw(point_shader)
    gpu.state.point_size_set(1.0)
    gpu.state.blend_set("NONE")


def register_overlay() -> bool:
    """Add the draw handler (once); False in background mode, where there is no viewport."""
    global _handle
    if bpy.app.background:
        return False
    if _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")
    return True


def unregister_overlay() -> None:
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None


def is_registered() -> bool:
    return _handle is not None
