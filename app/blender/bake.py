"""Bake a retarget result (pose-bone local quaternions per frame) into a NEW action on a rig.

`bake_result(obj, result, action_name=...)`:
  * creates a new Action per take (unique name; an existing action is never overwritten),
  * pushes the rig's current action onto a muted NLA track (kept, not deleted),
  * writes F-curves in bulk (`keyframe_points.add` + `foreach_set`) on slotted actions
    (Blender 4.4+/5.0: slot + layer + keyframe strip + channelbag) or `action.fcurves` (4.2),
  * honours each pose bone's rotation mode (quaternion with sign continuity, Euler without
    flips via `to_euler(mode, previous)`, axis-angle),
  * resamples from the result's fps (25) to the scene's fps, keeping the duration,
  * on generated Rigify rigs keys the FK controls and the limbs' `IK_FK` switches to FK (1.0).
It uses no operators, so an operator calling it is undone in one step.
"""
from __future__ import annotations

from typing import Any, Protocol

import bpy
import mathutils
import numpy as np

from ...core.rotations import continuous_quaternions
from . import actions as act

EULER_MODES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
SIGNGEN_TRACK_PREFIX = "SignGen kept: "


class BakeError(RuntimeError):
    """The rig cannot be baked onto; the message names the rig and what to do."""


class RetargetLike(Protocol):
    rotations: dict[str, np.ndarray]   # bone -> (T, 4) wxyz, pose-bone local (matrix_basis)
    root_location: np.ndarray | None   # (T, 3) or None
    fps: float


# ---------------------------------------------------------------- pure numpy helpers

def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation of (..., N, 4) unit quaternions at fractions (N,)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    sin_t = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / sin_t)
    w1 = np.where(small, u, np.sin(u * theta) / sin_t)
    out = w0[..., None] * q0 + w1[..., None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def resample_times(num_frames: int, src_fps: float, dst_fps: float) -> np.ndarray:
    """Source-frame positions (float) of the destination frames covering the same duration."""
    if num_frames < 1 or src_fps <= 0 or dst_fps <= 0:
        raise BakeError(f"cannot resample {num_frames} frames from {src_fps} to {dst_fps} fps")
    if abs(src_fps - dst_fps) < 1e-9:
        return np.arange(num_frames, dtype=np.float64)
    last = (num_frames - 1) * dst_fps / src_fps
    n_out = int(np.floor(last + 1e-6)) + 1
    return np.arange(n_out, dtype=np.float64) * src_fps / dst_fps


# A bone turning more than this between two source frames is flipping (a detector flip of the
# palm, a twist that changes sides), not moving: no pose between the two is the signer's.
FLIP_DEG = 90.0


def resample_quaternions(q: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(..., T, 4) -> (..., len(positions), 4): slerp at fractional source frames. Between two
    source frames where any bone turns more than FLIP_DEG, every bone takes the nearer source
    frame instead: slerping a forearm and its hand apart across a flip invents wrist angles
    no frame has (up to ~90 deg past the KALS limit on retimed real takes)."""
    q = continuous_quaternions(q)
    n = q.shape[-2]
    if positions.shape[0] == n and np.array_equal(positions, np.arange(n)):
        return q  # same rate: nothing to interpolate
    lo = np.clip(np.floor(positions).astype(int), 0, n - 1)
    hi = np.clip(lo + 1, 0, n - 1)
    u = positions - lo
    a, b = q[..., lo, :], q[..., hi, :]
    dots = np.abs(np.sum(a * b, axis=-1)).reshape(-1, len(positions))
    flip = (dots < np.cos(np.radians(FLIP_DEG) / 2)).any(axis=0)
    return continuous_quaternions(slerp(a, b, np.where(flip, np.round(u), u)))


def resample_linear(values: np.ndarray, positions: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    src = np.arange(len(values), dtype=np.float64)
    return np.stack([np.interp(positions, src, values[:, k]) for k in range(values.shape[1])],
                    axis=1)


def quaternions_to_euler(q: np.ndarray, mode: str) -> np.ndarray:
    """(T, 4) wxyz -> (T, 3) Euler angles in `mode`, each frame compatible with the previous
    one (no 360-degree jumps, no equivalent-triple flips)."""
    out = np.empty((len(q), 3), dtype=np.float64)
    previous = None
    for t, row in enumerate(q):
        quat = mathutils.Quaternion(row)
        euler = quat.to_euler(mode, previous) if previous is not None else quat.to_euler(mode)
        out[t] = euler
        previous = euler
    return out


def quaternions_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """(T, 4) wxyz (sign-continuous) -> (T, 4) (angle, x, y, z) as `rotation_axis_angle` holds."""
    out = np.empty((len(q), 4), dtype=np.float64)
    for t, row in enumerate(q):
        axis, angle = mathutils.Quaternion(row).to_axis_angle()
        out[t] = (angle, *axis)
    return out


# ---------------------------------------------------------------- rig checks

def check_bakeable(obj: Any) -> None:
    """Raise BakeError unless `obj` is a local, editable armature outside Edit mode."""
    if obj is None or getattr(obj, "type", None) != "ARMATURE":
        raise BakeError(f"{getattr(obj, 'name', obj)!r} is not an armature object: select the "
                        "character's armature to bake onto")
    # What works for both linked rigs and library overrides (whose armature data stays linked):
    # Make Local of the object AND its data (tested in tests/test_safety_messages.py).
    make_local = ("select it and use Object > Relations > Make Local > Selected Objects and "
                  "Data (a library override is not enough: its armature stays linked)")
    if obj.library is not None or obj.data.library is not None:
        lib = (obj.library or obj.data.library).filepath
        what = "is" if obj.library is not None else "has its armature data"
        raise BakeError(f"rig {obj.name!r} {what} linked from {lib}: linked data cannot take new "
                        f"animation; {make_local}")
    if obj.override_library is not None:
        raise BakeError(f"rig {obj.name!r} is a library override: its armature and actions come "
                        f"from the library file; {make_local}")
    anim = obj.animation_data
    if anim is not None and getattr(anim, "use_tweak_mode", False):
        raise BakeError(f"rig {obj.name!r} is in NLA tweak mode (editing a strip's action): "
                        "leave tweak mode in the NLA editor (Tab) before baking a new take")
    if obj.mode == "EDIT" or getattr(obj.data, "is_editmode", False):
        raise BakeError(f"rig {obj.name!r} is in Edit mode: switch to Object or Pose mode before "
                        "baking (edit-mode bones are not written back to the armature yet)")


def is_rigify_rig(obj: Any) -> bool:
    """Generated Rigify rigs carry a `rig_id` custom property on their armature data."""
    return "rig_id" in obj.data.keys()


def _same_rest(a: Any, b: Any, tol_deg: float = 1.0) -> bool:
    qa, qb = a.matrix_local.to_quaternion(), b.matrix_local.to_quaternion()
    return (a.head_local - b.head_local).length < 1e-4 and qa.rotation_difference(qb).angle \
        < np.radians(tol_deg)


def rigify_control(obj: Any, bone: str) -> str:
    """The control a Rigify rig animates in place of a DEF-/ORG- bone (same rest orientation):
    `ORG-upper_arm.L` -> `upper_arm_fk.L`, `DEF-f_index.01.L` -> `f_index.01.L`; the name
    itself when it is no DEF/ORG bone or no such control exists."""
    for prefix in ("DEF-", "ORG-"):
        if bone.startswith(prefix):
            base = bone[len(prefix):]
            break
    else:
        return bone
    stem, dot, side = base.rpartition(".")
    candidates = [f"{stem}_fk.{side}", base] if dot and side in ("L", "R") else \
        [f"{base}_fk", base]
    source = obj.data.bones.get(bone)
    for name in candidates:
        target = obj.data.bones.get(name)
        if target is not None and source is not None and _same_rest(source, target):
            return name
    return bone


def _bone_path(bone: str, prop: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'


def _bone_prop_path(bone: str, prop: str) -> str:
    return (f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'
            f'["{bpy.utils.escape_identifier(prop)}"]')


# ---------------------------------------------------------------- the bake

def bake_result(obj: Any, result: RetargetLike, *, action_name: str, start_frame: int = 1,
                scene_fps: float | None = None, root_bone: str | None = None,
                interpolation: str = "LINEAR", mute_previous: bool = True,
                rigify_fk: bool = True) -> bpy.types.Action:
    """Bake `result` onto armature `obj` as a new action; returns it (already assigned).

    scene_fps:  the output rate; None = the scene's `render.fps / render.fps_base`.
    root_bone:  the pose bone `result.root_location` (pose-bone local location, (T, 3)) is keyed
                on; None = `result.root_bone` when the result names one, else the object's
                own location (world space).
    The rig's previous action moves to a NLA track named "SignGen kept: <action>"
    (muted unless `mute_previous=False`).
    """
    check_bakeable(obj)
    rotations = dict(getattr(result, "rotations", {}) or {})
    src_fps = float(getattr(result, "fps", 25.0))
    if not rotations:
        raise BakeError(f"nothing to bake onto {obj.name!r}: the retarget result has no bone "
                        "rotations (was the bone map empty?)")
    if scene_fps is None:
        render = bpy.context.scene.render
        scene_fps = render.fps / render.fps_base
    lengths = {len(np.asarray(q)) for q in rotations.values()}
    if len(lengths) != 1:
        raise BakeError(f"bone rotation tracks differ in length: {sorted(lengths)}")
    num_frames = lengths.pop()

    # Rigify: animate the FK controls, not the constrained DEF/ORG bones.
    rigify = rigify_fk and is_rigify_rig(obj)
    targets: dict[str, np.ndarray] = {}
    for bone, quats in rotations.items():
        name = rigify_control(obj, bone) if rigify else bone
        targets[name] = np.asarray(quats, dtype=np.float64)
    missing = [b for b in targets if obj.pose.bones.get(b) is None]
    if missing:
        raise BakeError(f"rig {obj.name!r} has no pose bones {missing[:8]}"
                        f"{' ...' if len(missing) > 8 else ''}: the result was retargeted for a "
                        "different rig or bone map")
    for bone, quats in targets.items():
        if quats.shape != (num_frames, 4) or not np.isfinite(quats).all():
            raise BakeError(f"bone {bone!r}: rotations must be finite (T, 4) wxyz, got "
                            f"{quats.shape}")

    root_location = getattr(result, "root_location", None)
    root_name = root_bone or getattr(result, "root_bone", None)
    if root_location is not None:
        root_location = np.asarray(root_location, dtype=np.float64)
        if root_location.shape != (num_frames, 3) or not np.isfinite(root_location).all():
            raise BakeError(f"root_location must be finite ({num_frames}, 3), got "
                            f"{root_location.shape}")
        if root_name and obj.pose.bones.get(root_name) is None:
            raise BakeError(f"rig {obj.name!r} has no root bone {root_name!r}")

    locations = {rigify_control(obj, b) if rigify else b: np.asarray(v, dtype=np.float64)
                 for b, v in (getattr(result, "locations", None) or {}).items()}
    for bone, loc in locations.items():
        if obj.pose.bones.get(bone) is None:
            raise BakeError(f"rig {obj.name!r} has no pose bone {bone!r} (bone location track)")
        if loc.shape != (num_frames, 3) or not np.isfinite(loc).all():
            raise BakeError(f"bone {bone!r}: locations must be finite ({num_frames}, 3), got "
                            f"{loc.shape}")
    properties = dict(getattr(result, "bone_properties", None) or {})
    for bone in properties:
        if obj.pose.bones.get(bone) is None:
            raise BakeError(f"rig {obj.name!r} has no pose bone {bone!r} (custom property "
                            "switch of the preset)")

    positions = resample_times(num_frames, src_fps, float(scene_fps))
    frames = start_frame + np.arange(len(positions), dtype=np.float64)

    act.push_active_to_nla(obj, track_name=act._truncate_utf8(
        SIGNGEN_TRACK_PREFIX + (obj.animation_data.action.name
                                if obj.animation_data and obj.animation_data.action else ""), 60),
        mute=mute_previous)
    action = bpy.data.actions.new(act.unique_action_name(action_name))
    writer = act.ActionWriter(action, obj)

    names = list(targets)
    resampled = resample_quaternions(np.stack([targets[n] for n in names]), positions)
    for bone, q in zip(names, resampled):
        pose_bone = obj.pose.bones[bone]
        mode = pose_bone.rotation_mode
        if mode == "QUATERNION":
            path, channels = _bone_path(bone, "rotation_quaternion"), q
        elif mode == "AXIS_ANGLE":
            path, channels = _bone_path(bone, "rotation_axis_angle"), quaternions_to_axis_angle(q)
        elif mode in EULER_MODES:
            path, channels = _bone_path(bone, "rotation_euler"), quaternions_to_euler(q, mode)
        else:
            raise BakeError(f"bone {bone!r} has an unknown rotation mode {mode!r}")
        act.write_channels(writer, path, frames, channels, interpolation, group=bone)

    if root_location is not None:
        loc = resample_linear(root_location, positions)
        if root_name:
            path, group = _bone_path(root_name, "location"), root_name
        else:
            path, group = "location", "Object Transforms"
        for k in range(3):
            act.write_keys(writer.fcurve(path, k, group=group), frames, loc[:, k], interpolation)

    for bone, loc in locations.items():
        loc = resample_linear(loc, positions)
        for k in range(3):
            act.write_keys(writer.fcurve(_bone_path(bone, "location"), k, group=bone), frames,
                           loc[:, k], interpolation)

    # Switches the preset asks for (`result.bone_properties`): set, and keyed for the take.
    switches: dict[tuple[str, str], float] = {}
    if rigify:
        for pose_bone in obj.pose.bones:
            if "IK_FK" in pose_bone.keys():
                switches[(pose_bone.name, "IK_FK")] = 1.0
    for bone, props in properties.items():
        for key, value in props.items():
            switches[(bone, key)] = float(value)
    # Rigify limbs blend ORG bones between IK and FK by `IK_FK` (1.0 = FK): FK for the whole
    # take, so the FK controls baked above drive the deform bones.
    for (bone, key), value in switches.items():
        pose_bone = obj.pose.bones[bone]
        if key not in pose_bone.keys():  # the F-curve needs a property to animate
            pose_bone[key] = value
        act.write_keys(writer.fcurve(_bone_prop_path(bone, key), 0, group=bone),
                       frames[:1], np.array([value]), "CONSTANT")

    action["signgen_source_fps"] = src_fps
    action["signgen_scene_fps"] = float(scene_fps)
    action["signgen_start_frame"] = int(start_frame)
    act.assign_action(obj, action, writer.slot)
    return action


def signgen_tracks(obj: Any) -> list[Any]:
    """NLA tracks holding takes `bake_result` moved aside on `obj`."""
    anim = obj.animation_data
    if anim is None:
        return []
    return [t for t in anim.nla_tracks if t.name.startswith(SIGNGEN_TRACK_PREFIX)]
