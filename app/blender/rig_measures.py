"""Measures of a rig taken from its mesh in Blender (the pure rig model has no mesh).

    mesh_nose(obj, bone_map)       world position of the rig's nose tip, or None
    rig_nose(obj, rig, bone_map)   the same as RetargetOptions.rig_nose wants it: (height above
                                   the shoulder line, distance in front of it) in the rig's
                                   shoulder widths, or None (the solver's default is used)

Place mode puts a hand near the signer's face relative to the rig's nose; a character with a
longer neck or a flatter face than the default (the MPFB human's) would otherwise touch its
face in the wrong place. rigs.fidelity measures its targets with the same nose.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ...core.roles import shoulder_frame
from ...rigs.shoulders import relaxed_shoulders

# A measured nose outside these (shoulder widths) is not a nose (a hat, a prop, a rig that
# does not stand upright): the solver's default is used instead.
_NOSE_HEIGHT = (0.2, 1.5)
_NOSE_FORWARD = (-0.2, 1.2)
_UPRIGHT_DEG = 45.0   # as the solver's upright check (rigs.solver._Solver._body_up)
_MIDLINE = 0.04       # shoulder widths either side of the midline where the nose tip is sought
_MIDLINE_BEHIND = 0.05  # ... unless the midline's best stands this much further back (sw)


def _rest_positions(mesh: Any) -> np.ndarray:
    """(N, 3) float64 vertex positions of a mesh datablock, read in bulk as the float32 they
    are stored in (the "position" attribute is one memory copy; `vertices.foreach_get` into
    float32 the fallback; reading into float64 converts value by value, ~4x slower)."""
    n = len(mesh.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    attribute = mesh.attributes.get("position") if hasattr(mesh, "attributes") else None
    if attribute is not None and attribute.data_type == "FLOAT_VECTOR" and len(attribute.data) == n:
        attribute.data.foreach_get("vector", co)
    else:
        mesh.vertices.foreach_get("co", co)
    return co.reshape(n, 3).astype(np.float64)


def mesh_nose(obj: Any, bone_map: Mapping[str, str]) -> np.ndarray | None:
    """World position of the rig's nose tip at rest: the most forward vertex (along the rig's
    left x world up) above the head bone's head, over the meshes this armature deforms,
    preferring the vertices within _MIDLINE shoulder widths of the midline between the
    shoulders unless they all stand more than _MIDLINE_BEHIND further back (a low-poly head
    with no vertex column down its middle); None without such a mesh (Blender's generated
    Rigify has none). The midline keeps eyes, brows or glasses that stand as far forward as
    the nose from being taken for it (the MPFB T-pose export's most forward vertices are its
    eyes, 0.08-0.10 shoulder widths to the side and 0.1 above the nose)."""
    import bpy

    if "head" not in bone_map or "left_upper_arm" not in bone_map \
            or "right_upper_arm" not in bone_map:
        return None
    world = np.array(obj.matrix_world)
    bones = obj.data.bones

    def w(p: Any) -> np.ndarray:
        return world[:3, :3] @ np.array(p) + world[:3, 3]

    l_head = w(bones[bone_map["left_upper_arm"]].head_local)
    r_head = w(bones[bone_map["right_upper_arm"]].head_local)
    mid, left = (l_head + r_head) / 2, l_head - r_head
    width = max(float(np.linalg.norm(left)), 1e-12)
    left /= width
    forward = np.cross(left, [0.0, 0.0, 1.0])
    head_z = w(bones[bone_map["head"]].head_local)[2]
    heads = []
    for mesh in bpy.data.objects:
        if mesh.type != "MESH" or not any(m.type == "ARMATURE" and m.object is obj
                                          for m in mesh.modifiers):
            continue
        co = _rest_positions(mesh.data)
        mw = np.array(mesh.matrix_world)
        pts = co @ mw[:3, :3].T + mw[:3, 3]
        heads.append(pts[pts[:, 2] > head_z])
    pts = np.concatenate(heads) if heads else np.zeros((0, 3))
    if not len(pts):
        return None
    ahead = pts @ forward
    best = pts[np.argmax(ahead)]
    middle = np.abs((pts - mid) @ left) < _MIDLINE * width
    if middle.any():
        on_midline = pts[middle][np.argmax(ahead[middle])]
        if on_midline @ forward >= best @ forward - _MIDLINE_BEHIND * width:
            return on_midline
    return best


def rig_nose(obj: Any, rig: Any, bone_map: Mapping[str, str]) -> tuple[float, float] | None:
    """RetargetOptions.rig_nose measured on the rig's mesh (see the module docstring); None
    without a mesh, for a rig not standing upright in the world, or for an implausible point."""
    arms = [bone_map.get(f"{s}_upper_arm") for s in ("left", "right")]
    low = next((bone_map[r] for r in ("hips", "spine") if r in bone_map), None)
    if None in arms:
        return None
    wm = rig.world_matrix
    # relative to the shoulders with the arms down (rigs.shoulders), as the solver's sign space
    relaxed = relaxed_shoulders(rig, bone_map, rig.direction_to_armature(np.array([0.0, 0.0, 1.0])))
    left, right = (wm[:3, :3] @ relaxed[s] + wm[:3, 3] for s in ("left", "right"))
    if low is not None:   # mesh_nose looks along world up: only for a standing rig
        spine = (left + right) / 2 - (wm[:3, :3] @ rig.bones[low].head + wm[:3, 3])
        length = float(np.linalg.norm(spine))
        if length > 1e-9 and spine[2] / length < np.cos(np.radians(_UPRIGHT_DEG)):
            return None
    nose = mesh_nose(obj, bone_map)
    if nose is None:
        return None
    try:
        frame = shoulder_frame(left, right, np.array([0.0, 0.0, 1.0]))
    except ValueError:
        return None
    _, up, ahead = frame.to_canonical(nose)
    if not (_NOSE_HEIGHT[0] < up < _NOSE_HEIGHT[1] and _NOSE_FORWARD[0] < ahead < _NOSE_FORWARD[1]):
        return None
    return float(up), float(ahead)
