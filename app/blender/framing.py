"""A preview camera that frames the character: its evaluated, skinned meshes from the chest up
plus wherever the hands go, over the take's frames, for rigs at any object scale and rest pose.

What is framed
  * the meshes the armature deforms (an Armature modifier pointing at it) or carries (parented
    to it or one of its bones), as the depsgraph evaluates them on each sampled frame: world
    vertices, so a 0.01-scaled armature (Mixamo / three.js exports) frames its 1.8 m character;
    hidden-in-render meshes, SignGen's own highlight spheres and unrelated meshes are left out;
  * from the chest up: vertices above the chest line (CHEST_BELOW shoulder widths under the
    shoulders), and every vertex near a hand (HAND_REACH shoulder widths from the wrist), so
    hands that drop to the hips stay in view;
  * a rig without meshes: its evaluated bones (heads and tails) by the same rule, padded by
    BONE_PAD shoulder widths since bones have no flesh.

The camera is perspective by default (50 mm), level, in front of the signer (the side the
chest faces: left x up), at the distance where every framed point projects inside the frame
with `margin` to spare on the limiting side.
"""
from __future__ import annotations

import json
from typing import Any, Iterable, Mapping

import bpy
import numpy as np
from mathutils import Vector

CAMERA_NAME = "SignGen Camera"
CHEST_BELOW = 0.6   # shoulder widths from the shoulder line down to the chest line
HAND_REACH = 0.55   # shoulder widths around the wrist: palm and fingers
BONE_PAD = 0.15     # shoulder widths added around bones when there is no mesh
LENS_MM = 50.0
_HEAD_ROLES = ("head", "neck")


class FramingError(RuntimeError):
    """Nothing of the character can be framed; the message says why."""


def _highlight_objects(rig: Any) -> set[str]:
    from .highlight import RECORD_KEY
    try:
        return set(json.loads(rig[RECORD_KEY])["objects"]) if RECORD_KEY in rig.keys() else set()
    except (ValueError, KeyError, TypeError):
        return set()


def _carried_by(obj: Any, rig: Any) -> bool:
    parent = obj.parent
    while parent is not None:
        if parent == rig:
            return True
        parent = parent.parent
    return False


def character_meshes(scene: Any, rig: Any) -> list[Any]:
    """Mesh objects of `scene` that `rig` deforms (Armature modifier) or carries (parent)."""
    skip = _highlight_objects(rig)
    # objects of excluded collections are not evaluated (nor rendered): the view layer's only
    layer = bpy.context.view_layer if bpy.context.scene == scene else scene.view_layers[0]
    out = []
    for obj in layer.objects:
        if obj is None or obj.type != 'MESH' or obj.name in skip or obj.hide_render:
            continue
        deformed = any(m.type == 'ARMATURE' and m.object == rig and m.show_render
                       for m in obj.modifiers)
        if deformed or _carried_by(obj, rig):
            out.append(obj)
    return out


def _mesh_points(depsgraph: Any, obj: Any, stride: int) -> np.ndarray:
    """World vertices of the evaluated (deformed) mesh, every `stride`-th one."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
    finally:
        evaluated.to_mesh_clear()
    local = co.reshape(-1, 3)[::max(stride, 1)].astype(np.float64)
    matrix = np.array(evaluated.matrix_world, dtype=np.float64)
    return local @ matrix[:3, :3].T + matrix[:3, 3]


def _bone_points(rig: Any) -> np.ndarray:
    matrix = np.array(rig.matrix_world, dtype=np.float64)
    local = np.array([p for pb in rig.pose.bones for p in (pb.head, pb.tail)], dtype=np.float64)
    return local.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]


def _world_head(rig: Any, bone_map: Mapping[str, str], role: str,
                end: str = "head") -> np.ndarray | None:
    name = bone_map.get(role)
    pose_bone = rig.pose.bones.get(name) if name else None
    if pose_bone is None:
        return None
    return np.array(rig.matrix_world @ getattr(pose_bone, end), dtype=np.float64)


def _wrist(rig: Any, bone_map: Mapping[str, str], side: str) -> np.ndarray | None:
    """The hand bone's head, else the forearm's tail (body-only rigs such as OpenPose's)."""
    hand = _world_head(rig, bone_map, f"{side}_hand")
    return hand if hand is not None else _world_head(rig, bone_map, f"{side}_forearm", "tail")


def _body_axes(rig: Any, bone_map: Mapping[str, str]) -> tuple[np.ndarray, float | None]:
    """(signer's left, horizontal unit vector) and the shoulder width (None when unknown)."""
    left = _world_head(rig, bone_map, "left_upper_arm")
    right = _world_head(rig, bone_map, "right_upper_arm")
    up = np.array([0.0, 0.0, 1.0])
    if left is not None and right is not None and np.linalg.norm(left - right) > 1e-9:
        lateral, width = left - right, float(np.linalg.norm(left - right))
    else:
        lateral, width = np.array(rig.matrix_world.to_3x3() @ Vector((1.0, 0.0, 0.0))), None
    lateral = lateral - up * lateral.dot(up)
    return lateral / max(float(np.linalg.norm(lateral)), 1e-12), width


def _keep_upper_body(points: np.ndarray, rig: Any, bone_map: Mapping[str, str],
                     width: float | None) -> np.ndarray:
    """Points above the chest line or near a hand (all points when the rig has no shoulders)."""
    shoulders = [p for p in (_world_head(rig, bone_map, "left_upper_arm"),
                             _world_head(rig, bone_map, "right_upper_arm")) if p is not None]
    if width is None or not shoulders:
        return points
    chest = float(np.mean([p[2] for p in shoulders])) - CHEST_BELOW * width
    keep = points[:, 2] >= chest
    for side in ("left", "right"):
        wrist = _wrist(rig, bone_map, side)
        if wrist is not None:
            keep |= np.linalg.norm(points - wrist, axis=1) <= HAND_REACH * width
    return points[keep]


def framing_points(scene: Any, rig: Any, bone_map: Mapping[str, str], frames: Iterable[int],
                   max_vertices: int = 20000) -> tuple[np.ndarray, str]:
    """World points to frame over `frames` and where they came from ('mesh' or 'bones')."""
    meshes = character_meshes(scene, rig)
    counts = {m.name: max(len(m.data.vertices), 1) for m in meshes}
    stride = max(1, int(np.ceil(sum(counts.values()) / max_vertices)))
    lateral, width = _body_axes(rig, bone_map)
    current, subframe = scene.frame_current, scene.frame_subframe
    samples: list[np.ndarray] = []
    try:
        for frame in list(frames) or [current]:
            scene.frame_set(int(frame))
            if meshes:
                depsgraph = bpy.context.evaluated_depsgraph_get()
                points = np.concatenate([_mesh_points(depsgraph, m, stride) for m in meshes])
            else:
                points = _bone_points(rig)
            samples.append(_keep_upper_body(points, rig, bone_map, width))
    finally:
        scene.frame_set(current, subframe=subframe)
    points = np.concatenate(samples) if samples else np.zeros((0, 3))
    if not len(points):
        raise FramingError(f"rig {rig.name!r}: nothing to frame (no mesh vertices, no bones)")
    if meshes:
        return points, "mesh"
    pad = BONE_PAD * (width or float(np.ptp(points, axis=0).max()) / 4)
    offsets = np.array([[dx, dy, dz] for dx in (-pad, pad) for dy in (-pad, pad)
                        for dz in (-pad, pad)])
    return (points[:, None, :] + offsets[None]).reshape(-1, 3), "bones"


def fit_camera(points: np.ndarray, lateral: np.ndarray, aspect: float, margin: float,
               lens_mm: float = LENS_MM, sensor_mm: float = 36.0
               ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(location, forward, nearest depth, farthest depth) of a level perspective camera with
    horizontal sensor fit looking against `forward` (the signer's front) that shows every
    point with `margin` (>= 1) to spare on the limiting side."""
    up = np.array([0.0, 0.0, 1.0])
    forward = np.cross(lateral, up)
    forward /= np.linalg.norm(forward)
    u, v, w = points @ lateral, points @ up, points @ forward
    cu, cv = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
    tan_x = sensor_mm / (2 * lens_mm) / margin
    tan_y = tan_x / aspect
    # depth of point i = camera_w - w_i; it fits when |u_i - cu| <= tan_x * depth (same in v)
    camera_w = float(np.max(np.maximum(w + np.abs(u - cu) / tan_x, w + np.abs(v - cv) / tan_y)))
    location = lateral * cu + up * cv + forward * camera_w
    depth = camera_w - w
    return location, forward, float(depth.min()), float(depth.max())


def frame_character(scene: Any, rig: Any, bone_map: Mapping[str, str], frames: Iterable[int],
                    margin: float = 1.08, perspective: bool = True) -> Any:
    """Make (or reuse) "SignGen Camera", aim it at the character's upper body and hands over
    `frames`, and make it the scene camera. Orthographic when `perspective` is False."""
    points, _source = framing_points(scene, rig, bone_map, frames)
    lateral, _width = _body_axes(rig, bone_map)
    render = scene.render
    aspect = (render.resolution_x * render.pixel_aspect_x) / \
        max(render.resolution_y * render.pixel_aspect_y, 1e-9)
    camera = bpy.data.objects.get(CAMERA_NAME)
    if camera is None or camera.type != 'CAMERA':
        camera = bpy.data.objects.new(CAMERA_NAME, bpy.data.cameras.new(CAMERA_NAME))
    if camera.name not in scene.collection.objects:
        scene.collection.objects.link(camera)
    data = camera.data
    data.sensor_fit, data.sensor_width, data.lens = 'HORIZONTAL', 36.0, LENS_MM
    location, forward, near, far = fit_camera(points, lateral, aspect, margin)
    if perspective:
        data.type = 'PERSP'
    else:
        data.type = 'ORTHO'
        up = np.array([0.0, 0.0, 1.0])
        u, v = points @ lateral, points @ up
        data.ortho_scale = float(max(np.ptp(u), np.ptp(v) * aspect) * margin)
    data.clip_start = max(near * 0.1, 1e-4)
    data.clip_end = far * 10.0 + 1e-3
    camera.location = Vector(location.tolist())
    camera.rotation_euler = Vector((-forward).tolist()).to_track_quat('-Z', 'Y').to_euler()
    camera.scale = (1.0, 1.0, 1.0)
    scene.camera = camera
    bpy.context.view_layer.update()  # matrix_world now, for whoever projects through it
    return camera
