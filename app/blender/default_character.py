"""The project's own default character: Blender's Rigify human metarig, the Rigify rig generated
from it, and a simple body built from capsules along the deform bones, each capsule skinned
rigidly to its bone. Built at run time from what ships inside Blender; nothing is loaded from
outside the repository."""
from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Matrix, Vector

CHARACTER_NAME = "SignGen Character"
# Radius (m) of the capsule around each deform bone, by the bone's name without DEF- and side;
# bones not listed (face, breasts) get no geometry: the head sphere covers the face.
_RADII: dict[str, float] = {
    "spine": 0.13, "spine.001": 0.13, "spine.002": 0.14, "spine.003": 0.15,
    "spine.004": 0.055, "spine.005": 0.05, "pelvis": 0.08,
    "shoulder": 0.045, "upper_arm": 0.048, "upper_arm.001": 0.045,
    "forearm": 0.04, "forearm.001": 0.035, "hand": 0.02,
    "palm.01": 0.013, "palm.02": 0.013, "palm.03": 0.013, "palm.04": 0.012,
    "thumb.01": 0.012, "thumb.02": 0.011, "thumb.03": 0.01,
    "thigh": 0.08, "thigh.001": 0.07, "shin": 0.055, "shin.001": 0.048,
    "foot": 0.04, "toe": 0.03,
}
for _finger in ("f_index", "f_middle", "f_ring", "f_pinky"):
    for _k, _r in zip((1, 2, 3), (0.0095, 0.0085, 0.0075)):
        _RADII[f"{_finger}.0{_k}"] = _r
HEAD_BONE = "DEF-spine.006"
HEAD_RADIUS = 0.1
SEGMENTS = 10


def _stem(bone_name: str) -> str:
    """'DEF-forearm.L.001' -> 'forearm.001': the name without prefix and side."""
    name = bone_name[4:] if bone_name.startswith("DEF-") else bone_name
    return name.replace(".L", "").replace(".R", "")


def _capsule(head: Vector, tail: Vector, radius: float) -> tuple[np.ndarray, list[tuple]]:
    """A closed cylinder with pointed ends (a cheap capsule) from head to tail."""
    axis = tail - head
    length = max(axis.length, 1e-6)
    z = axis / length
    x = z.orthogonal().normalized()
    y = z.cross(x)
    angles = np.linspace(0.0, 2.0 * math.pi, SEGMENTS, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * radius
    basis = np.array([x, y])  # (2, 3)
    offsets = ring @ basis
    ends = np.array([head - z * radius * 0.6, tail + z * radius * 0.6])
    verts = np.concatenate([np.asarray(head) + offsets, np.asarray(tail) + offsets, ends])
    n = SEGMENTS
    faces: list[tuple] = []
    for i in range(n):
        j = (i + 1) % n
        faces.append((i, j, n + j, n + i))
        faces.append((2 * n, j, i))
        faces.append((2 * n + 1, n + i, n + j))
    return verts, faces


def _sphere(center: Vector, radius: float, rings: int = 8) -> tuple[np.ndarray, list[tuple]]:
    verts = [np.asarray(center) + (0.0, 0.0, -radius)]
    for r in range(1, rings):
        phi = math.pi * r / rings - math.pi / 2
        for s in range(SEGMENTS):
            theta = 2 * math.pi * s / SEGMENTS
            verts.append(np.asarray(center) + radius * np.array(
                [math.cos(phi) * math.cos(theta), math.cos(phi) * math.sin(theta), math.sin(phi)]))
    verts.append(np.asarray(center) + (0.0, 0.0, radius))
    top = len(verts) - 1
    faces: list[tuple] = []
    for s in range(SEGMENTS):
        faces.append((0, 1 + (s + 1) % SEGMENTS, 1 + s))
    for r in range(rings - 2):
        a, b = 1 + r * SEGMENTS, 1 + (r + 1) * SEGMENTS
        for s in range(SEGMENTS):
            t = (s + 1) % SEGMENTS
            faces.append((a + s, a + t, b + t, b + s))
    last = 1 + (rings - 2) * SEGMENTS
    for s in range(SEGMENTS):
        faces.append((last + s, last + (s + 1) % SEGMENTS, top))
    return np.array(verts), faces


def build_body(rig: bpy.types.Object, name: str) -> bpy.types.Object:
    """The body mesh: one capsule per listed deform bone (the head a sphere), each vertex
    weighted 1.0 to its bone, deformed by an Armature modifier and parented to the rig."""
    all_verts: list[np.ndarray] = []
    all_faces: list[tuple] = []
    groups: dict[str, list[int]] = {}
    count = 0
    for bone in rig.data.bones:
        if not bone.name.startswith("DEF-"):
            continue
        if bone.name == HEAD_BONE:
            center = (bone.head_local + bone.tail_local) / 2 + Vector((0.0, -0.02, 0.0))
            verts, faces = _sphere(center, HEAD_RADIUS)
        elif _stem(bone.name) in _RADII:
            verts, faces = _capsule(bone.head_local, bone.tail_local, _RADII[_stem(bone.name)])
        else:
            continue
        all_verts.append(verts)
        all_faces += [tuple(count + i for i in f) for f in faces]
        groups[bone.name] = list(range(count, count + len(verts)))
        count += len(verts)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.concatenate(all_verts).tolist(), [], all_faces)
    mesh.validate()
    mesh.shade_smooth() if hasattr(mesh, "shade_smooth") else None
    body = bpy.data.objects.new(name, mesh)
    for bone_name, indices in groups.items():
        body.vertex_groups.new(name=bone_name).add(indices, 1.0, 'REPLACE')
    modifier = body.modifiers.new("Armature", 'ARMATURE')
    modifier.object = rig
    body.parent = rig
    body.matrix_parent_inverse = Matrix.Identity(4)
    for coll in rig.users_collection:
        coll.objects.link(body)
    return body


def _ensure_rigify() -> None:
    import addon_utils
    loaded, enabled = addon_utils.check("rigify")
    if not enabled:
        addon_utils.enable("rigify", default_set=True)
    if not hasattr(bpy.ops.pose, "rigify_generate"):
        raise RuntimeError("the Rigify add-on (ships with Blender) could not be enabled")


def build_default_character(context: bpy.types.Context | None = None,
                            name: str = CHARACTER_NAME, with_body: bool = True
                            ) -> bpy.types.Object:
    """Add the default character to the scene; returns its generated Rigify armature (active,
    selected, in Object mode). Takes a few seconds (Rigify generation). `with_body=False`
    gives the bare Rigify rig."""
    context = context or bpy.context
    _ensure_rigify()
    if context.mode != 'OBJECT' and context.active_object is not None:
        bpy.ops.object.mode_set(mode='OBJECT')
    before = set(bpy.data.objects)
    bpy.ops.object.armature_human_metarig_add()
    metarig = context.active_object
    bpy.ops.pose.rigify_generate()
    rig = context.view_layer.objects.active
    if rig is None or rig == metarig or rig.type != 'ARMATURE':
        raise RuntimeError("Rigify did not generate a rig from the human metarig")
    # The metarig is only Rigify's input: remove it so the scene holds one character.
    meta_data = metarig.data
    bpy.data.objects.remove(metarig, do_unlink=True)
    if meta_data.users == 0:
        bpy.data.armatures.remove(meta_data)
    rig.name = name
    rig.data.name = name
    body = build_body(rig, f"{name} Body") if with_body else None
    for obj in set(bpy.data.objects) - before - {rig, body}:
        obj.hide_render = True  # Rigify's widget shapes: never in renders
    for obj in context.scene.objects:
        if obj.visible_get():
            obj.select_set(False)
    rig.select_set(True)
    context.view_layer.objects.active = rig
    rig["signgen_default_character"] = True
    return rig
