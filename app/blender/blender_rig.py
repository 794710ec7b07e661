"""bpy edge: read an armature object into a pure `Rig` (read-only, changes nothing)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...rigs.rig_model import Rig, RigBone, RigError


def _matrix(m: Any) -> np.ndarray:
    return np.array([[m[i][j] for j in range(4)] for i in range(4)], dtype=np.float64)


def _copy_sources(obj: Any, pose_bone: Any) -> tuple[str, ...]:
    """World-space COPY_TRANSFORMS sources on the same armature (how Rigify's ORG/DEF bones
    follow its controls). Influence is not checked: drivers (IK/FK switches) change it."""
    sources = []
    for con in pose_bone.constraints:
        if con.type != "COPY_TRANSFORMS" or con.mute or not getattr(con, "enabled", True):
            continue
        if getattr(con, "target", None) is not obj or not con.subtarget:
            continue
        if con.owner_space == "WORLD" and con.target_space == "WORLD":
            sources.append(con.subtarget)
    return tuple(sources)


def _copy_rotations(obj: Any, pose_bone: Any) -> tuple[tuple[str, float], ...]:
    """World-space, replace-mode COPY_ROTATION sources with their current influence."""
    out = []
    for con in pose_bone.constraints:
        if con.type != "COPY_ROTATION" or con.mute or not getattr(con, "enabled", True):
            continue
        if getattr(con, "target", None) is not obj or not con.subtarget or con.influence <= 0:
            continue
        if con.owner_space != "WORLD" or con.target_space != "WORLD":
            continue
        if getattr(con, "mix_mode", "REPLACE") != "REPLACE" or not (con.use_x and con.use_y and con.use_z):
            continue
        if con.invert_x or con.invert_y or con.invert_z:
            continue
        out.append((con.subtarget, float(con.influence)))
    return tuple(out)


def _rotation_limits(pose_bone: Any) -> dict[str, tuple[float, float]] | None:
    limits: dict[str, tuple[float, float]] = {}
    for axis in "xyz":
        if getattr(pose_bone, f"lock_ik_{axis}", False):
            limits[axis] = (0.0, 0.0)
        elif getattr(pose_bone, f"use_ik_limit_{axis}", False):
            limits[axis] = (float(getattr(pose_bone, f"ik_min_{axis}")),
                            float(getattr(pose_bone, f"ik_max_{axis}")))
    for con in pose_bone.constraints:
        if con.type == "LIMIT_ROTATION" and not con.mute and con.owner_space == "LOCAL":
            for axis in "xyz":
                if getattr(con, f"use_limit_{axis}", False):
                    limits[axis] = (float(getattr(con, f"min_{axis}")),
                                    float(getattr(con, f"max_{axis}")))
    clean = {k: (max(lo, -math.pi), min(hi, math.pi)) for k, (lo, hi) in limits.items()}
    return clean or None


_IK_FLAGS = tuple(f"{kind}_{axis}" for kind in ("lock_ik", "use_ik_limit") for axis in "xyz")


def _flagged_pose_bones(pose_bones: Any) -> set[str]:
    """Names of the pose bones with an IK lock or limit set (read in bulk, six flags)."""
    n = len(pose_bones)
    if not n:
        return set()
    flags = np.zeros(n, dtype=bool)
    value = np.empty(n, dtype=bool)
    for prop in _IK_FLAGS:
        pose_bones.foreach_get(prop, value)
        flags |= value
    names = pose_bones.keys()
    return {names[i] for i in np.flatnonzero(flags)}


def rig_from_armature(obj: Any) -> Rig:
    """A `Rig` from a Blender armature object: rest data from `obj.data.bones`, constraints and
    limits from `obj.pose.bones`, `obj.matrix_world` as the world matrix."""
    if obj is None or getattr(obj, "type", None) != "ARMATURE":
        raise RigError(f"{getattr(obj, 'name', obj)!r} is not an armature object")
    bones: dict[str, RigBone] = {}
    data = obj.data.bones
    # Rest data in bulk reads (the same float32 values as bone by bone; matrices come
    # column-major), checked in bulk: a Rigify rig has ~700-900 bones.
    n = len(data)
    heads, tails = np.empty(n * 3, np.float32), np.empty(n * 3, np.float32)
    mats = np.empty(n * 16, np.float32)
    inherit = np.empty(n, dtype=bool)
    data.foreach_get("head_local", heads)
    data.foreach_get("tail_local", tails)
    data.foreach_get("matrix_local", mats)
    data.foreach_get("use_inherit_rotation", inherit)
    heads, tails = heads.reshape(n, 3).astype(np.float64), tails.reshape(n, 3).astype(np.float64)
    mats = mats.reshape(n, 4, 4).transpose(0, 2, 1).astype(np.float64)
    finite = (np.isfinite(heads).all(axis=1) & np.isfinite(tails).all(axis=1)
              & np.isfinite(mats).all(axis=(1, 2)))
    names = data.keys()
    if not finite.all():
        raise RigError(f"bone {names[int(np.argmin(finite))]!r}: non-finite rest data")
    pose_bones = obj.pose.bones if obj.pose is not None else None
    by_name = dict(zip(pose_bones.keys(), pose_bones)) if pose_bones is not None else {}
    # Only bones with constraints or IK flags have anything more to read.
    flagged = _flagged_pose_bones(pose_bones) if pose_bones is not None else set()
    for i, b in enumerate(data):
        name = names[i]
        pb = by_name.get(name)
        parent = b.parent
        if pb is not None and (name in flagged or len(pb.constraints)):
            sources, rotations, limits = (_copy_sources(obj, pb), _copy_rotations(obj, pb),
                                          _rotation_limits(pb))
        else:
            sources, rotations, limits = (), (), None
        bones[name] = RigBone.checked(
            name=name, parent=parent.name if parent is not None else None, head=heads[i],
            tail=tails[i], matrix=mats[i], copy_sources=sources, copy_rotations=rotations,
            inherit_rotation=bool(inherit[i]), rotation_limits=limits)
    if not bones:
        raise RigError(f"armature {obj.name!r} has no bones")
    return Rig(name=obj.name, bones=bones, world_matrix=_matrix(obj.matrix_world))
