"""bpy edge: the pose a rig's active action gives at any (sub)frame, without the depsgraph.

`baked_basis(obj, frames)` reads the active action's pose-bone channels in bulk and
interpolates them the way Blender's F-curves do for the keys `app.blender.bake` writes
(LINEAR keys, CONSTANT extrapolation); channels the action does not animate keep the pose
bone's own value. It returns per-bone (T, 4, 4) `matrix_basis` stacks for `Rig.pose`
(rigs/rig_model.py), or raises `Unsupported` naming what it cannot follow (an NLA stack, an
animated object transform, Bezier keys, F-curve modifiers ...): the caller then steps the
depsgraph instead.
"""
from __future__ import annotations

import re
from typing import Any

import numpy as np

from ...core.rotations import axis_angle_matrix
from ...rigs.ik import quaternion_to_matrix  # normalises, as Blender does
from . import actions as act

_BONE_PATH = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.(\w+)$')
_BONE_PROP = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\["((?:[^"\\]|\\.)*)"\]$')
# Display-only pose-bone channels (the KALS highlight colours): they do not move the pose.
_BONE_DISPLAY = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.color\.')
_CHANNELS = {"location": 3, "scale": 3, "rotation_quaternion": 4, "rotation_euler": 3,
             "rotation_axis_angle": 4}
_LINEAR, _CONSTANT = act.INTERPOLATION_VALUES["LINEAR"], act.INTERPOLATION_VALUES["CONSTANT"]


class Unsupported(Exception):
    """The rig's animation is something `baked_basis` does not model (the message says what)."""


def _unescape(name: str) -> str:
    return re.sub(r"\\(.)", r"\1", name)


def _active_take(obj: Any) -> tuple[Any, Any]:
    anim = obj.animation_data
    if anim is None or anim.action is None:
        raise Unsupported("the rig has no active action (an NLA take plays from its strip)")
    if getattr(anim, "use_tweak_mode", False):
        raise Unsupported("the rig is in NLA tweak mode")
    if anim.use_nla and any(not t.mute and len(t.strips) for t in anim.nla_tracks):
        raise Unsupported("unmuted NLA tracks blend under the action")
    if getattr(anim, "action_influence", 1.0) != 1.0 or \
            getattr(anim, "action_blend_type", "REPLACE") != "REPLACE":
        raise Unsupported("the action is blended (influence or blend type)")
    return anim.action, getattr(anim, "action_slot", None)


def _evaluate(curve: Any, frames: np.ndarray) -> np.ndarray:
    """F-curve values at `frames`: linear between keys, held outside them (constant
    extrapolation), as Blender evaluates the keys `write_keys` makes."""
    if curve.mute or len(curve.modifiers) or curve.extrapolation != "CONSTANT":
        raise Unsupported(f"F-curve {curve.data_path}[{curve.array_index}] is muted, has "
                          "modifiers or extrapolates")
    keys_t, keys_v = act.read_keys(curve)
    if len(keys_t) == 0:
        raise Unsupported(f"F-curve {curve.data_path} has no keys")
    modes = np.empty(len(keys_t), dtype=np.int32)
    curve.keyframe_points.foreach_get("interpolation", modes)
    if len(keys_t) > 1 and not (modes[:-1] == _LINEAR).all():
        raise Unsupported(f"F-curve {curve.data_path} has keys that are not LINEAR")
    if len(keys_t) > 1 and not (np.diff(keys_t) > 0).all():
        raise Unsupported(f"F-curve {curve.data_path} has keys on the same frame")
    return np.interp(frames, keys_t.astype(np.float64), keys_v.astype(np.float64))


def _euler_matrices(angles: np.ndarray, order: str) -> np.ndarray:
    """(T, 3) Euler angles (X, Y, Z components) in Blender's `order` -> (T, 3, 3): the first
    axis of the order turns first (XYZ: Rz @ Ry @ Rx)."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.broadcast_to(np.eye(3), (len(angles), 3, 3)).copy()
    for axis in order:
        k = "XYZ".index(axis)
        r = np.broadcast_to(np.eye(3), (len(angles), 3, 3)).copy()
        i, j = [(1, 2), (2, 0), (0, 1)][k]
        r[:, i, i], r[:, i, j], r[:, j, i], r[:, j, j] = c[:, k], -s[:, k], s[:, k], c[:, k]
        out = r @ out
    return out


def _axis_angle_matrices(v: np.ndarray) -> np.ndarray:
    """(T, 4) (angle, axis x, y, z; any axis length: Blender normalises) -> (T, 3, 3)."""
    axis = v[:, 1:] / np.maximum(np.linalg.norm(v[:, 1:], axis=-1, keepdims=True), 1e-30)
    return axis_angle_matrix(axis, v[:, 0])


def baked_basis(obj: Any, frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-bone (T, 4, 4) `matrix_basis` of `obj` at scene `frames` (float), for every bone the
    active action animates or whose own pose is not the rest pose."""
    action, slot = _active_take(obj)
    frames = np.asarray(frames, dtype=np.float64)
    channels: dict[str, dict[str, dict[int, np.ndarray]]] = {}
    for curve in act.action_fcurves(action, slot):
        path = curve.data_path
        m = _BONE_PATH.match(path)
        if m is None:
            if _BONE_PROP.match(path) or _BONE_DISPLAY.match(path):
                continue  # custom properties (IK/FK switches, highlight values), colours
            raise Unsupported(f"the action animates {path!r}, not only pose-bone channels")
        bone, prop = _unescape(m.group(1)), m.group(2)
        if prop not in _CHANNELS:
            raise Unsupported(f"the action animates pose bone property {prop!r}")
        if curve.group is not None and curve.group.mute:
            raise Unsupported(f"channel group {curve.group.name!r} is muted")
        channels.setdefault(bone, {}).setdefault(prop, {})[curve.array_index] = \
            _evaluate(curve, frames)
    pose_bones = obj.pose.bones
    n = len(pose_bones)
    flat = np.empty(n * 16, dtype=np.float32)
    pose_bones.foreach_get("matrix_basis", flat)
    own = flat.reshape(n, 4, 4).transpose(0, 2, 1)   # foreach_get gives column-major matrices
    moved = ~np.isclose(own, np.eye(4), atol=1e-7).all(axis=(1, 2))
    out: dict[str, np.ndarray] = {}
    for i in np.flatnonzero(moved):
        out[pose_bones[int(i)].name] = np.broadcast_to(own[i].astype(np.float64),
                                                       (len(frames), 4, 4))
    for bone, props in channels.items():
        pb = pose_bones.get(bone)
        if pb is None:
            continue  # Blender ignores channels of bones the rig does not have
        if not pb.bone.use_local_location and "location" in props:
            raise Unsupported(f"bone {bone!r} animates location in parent space")
        out[bone] = _basis(pb, props, len(frames))
    return out


def _track(pb: Any, props: dict, prop: str, size: int, frames: int) -> np.ndarray:
    current = np.array(getattr(pb, prop), dtype=np.float64).reshape(size)
    values = np.broadcast_to(current, (frames, size)).copy()
    for k, v in props.get(prop, {}).items():
        if k < size:
            values[:, k] = v
    return values


def _basis(pb: Any, props: dict, frames: int) -> np.ndarray:
    """matrix_basis = T(location) R(rotation in the bone's mode) S(scale), per frame."""
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        rot = quaternion_to_matrix(_track(pb, props, "rotation_quaternion", 4, frames))
    elif mode == "AXIS_ANGLE":
        rot = _axis_angle_matrices(_track(pb, props, "rotation_axis_angle", 4, frames))
    else:
        rot = _euler_matrices(_track(pb, props, "rotation_euler", 3, frames), mode)
    scale = _track(pb, props, "scale", 3, frames)
    out = np.zeros((frames, 4, 4))
    out[:, :3, :3] = rot * scale[:, None, :]
    out[:, :3, 3] = _track(pb, props, "location", 3, frames)
    out[:, 3, 3] = 1.0
    return out
