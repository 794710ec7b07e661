"""Blender's own retarget route, the baseline `bench_retarget.py` compares against.

What a competent Blender TD builds to put keypoints on a rig:
  1. the keypoints fitted to the rig (`keypoints_world`): shoulders on the rig's shoulders,
     arm and finger segments rebuilt with the rig's bone lengths and the signer's directions,
  2. one empty per keypoint, its location keyed on every frame (written in bulk, to be fair);
     the joints hand and finger bones aim at are pushed far out along their keypoint ray
     (`aim_points`), since Damped Track only sets a direction,
  3. an IK constraint on each forearm (chain through the upper arm) aiming at the wrist empty,
     with the elbow empty as pole target and the pole angle that keeps the rest pose,
  4. Damped Track on the clavicle (to the shoulder empty), the hand (to the middle-finger root)
     and every finger bone (to the next finger joint),
  5. `bpy.ops.nla.bake(visual_keying=True, clear_constraints=True)` into a new action,
  6. the helper empties, their actions and their collection removed (`remove_helpers`): the
     user is left with the rig and its baked action, as SignGen's route leaves it.
Also the measurement both routes share: per-bone direction error against the keypoints.
"""
from __future__ import annotations

import math
from typing import Any

import bpy
import mathutils
import numpy as np

from signgen.core import roles
from signgen.core.sequence import KeypointSequence
from signgen.core.skeleton import ARM_JOINTS, FINGER_CHAINS, L_SHOULDER, R_SHOULDER, hand_joint
from signgen.app.blender import actions as act


def rig_frame(obj: Any, bone_map: dict[str, str]) -> roles.CanonicalFrame:
    """The canonical frame on the rig in world space, as the solver places it
    (core.roles.shoulder_frame): anchor = mid-point of the rig's shoulder joints (upper-arm
    heads), +X towards its left shoulder, +Y the world up, one unit = its shoulder width."""
    world = obj.matrix_world
    left = np.array(world @ obj.data.bones[bone_map["left_upper_arm"]].head_local)
    right = np.array(world @ obj.data.bones[bone_map["right_upper_arm"]].head_local)
    return roles.shoulder_frame(left, right, np.array([0.0, 0.0, 1.0]))


AIM_REACH = 5.0  # aim targets this many rig shoulder widths out (about 1.7 m on a human)


def _head(obj: Any, bone: str) -> np.ndarray:
    return np.array(obj.matrix_world @ obj.data.bones[bone].head_local)


def _median_length(vectors: np.ndarray) -> float:
    """Median length of (T, 3) vectors over the frames where they are finite and non-zero."""
    lengths = np.linalg.norm(vectors, axis=-1)
    lengths = lengths[np.isfinite(lengths) & (lengths > 1e-9)]
    return float(np.median(lengths)) if lengths.size else 0.0


def _joint_head(obj: Any, bone_map: dict[str, str], roles: tuple[str, ...]) -> np.ndarray | None:
    """World rest head of the first mapped bone among `roles` (bones that start at a joint)."""
    for role in roles:
        bone = bone_map.get(role)
        if bone and bone in obj.data.bones:
            return _head(obj, bone)
    return None


def _clavicle_carry(obj: Any, bone_map: dict[str, str], side: str, targets: np.ndarray,
                    rest_head: np.ndarray) -> np.ndarray:
    """(T, 3) where the upper-arm head lands once the clavicle's Damped Track aims at
    `targets`: the rest head turned about the clavicle head by the minimal rotation (what
    Damped Track does; the clavicle's parent, the spine, is not animated)."""
    clavicle = bone_map.get(f"{side}_shoulder")
    if not clavicle or clavicle not in obj.data.bones:
        return np.broadcast_to(rest_head, targets.shape).copy()
    world = obj.matrix_world @ obj.data.bones[clavicle].matrix_local
    pivot, axis = np.array(world.translation), mathutils.Vector(world.to_3x3().col[1])
    offset = mathutils.Vector(rest_head - pivot)
    out = np.empty_like(targets)
    for t, target in enumerate(targets):
        aim = mathutils.Vector(target - pivot)
        if not np.all(np.isfinite(target)) or aim.length < 1e-9:
            out[t] = rest_head
            continue
        out[t] = pivot + np.array(axis.rotation_difference(aim) @ offset)
    return out


def _extend(start: np.ndarray, src_from: np.ndarray, src_to: np.ndarray, length: float | None,
            scale: float) -> np.ndarray:
    """(T, 3) `start` + the signer's segment from -> to, at the rig's `length` (its direction
    kept); where the rig has no such length, or the signer's segment vanishes, the segment
    uniformly scaled by `scale` instead."""
    seg = src_to - src_from
    norm = np.linalg.norm(seg, axis=-1, keepdims=True)
    if length is None:
        return start + scale * seg
    fitted = seg * (length / np.where(norm > 1e-9, norm, 1.0))
    return start + np.where(norm > 1e-9, fitted, scale * seg)


def _bone_span(obj: Any, bone_map: dict[str, str], role: str, next_role: str | None
               ) -> float | None:
    """Rest length of `role`'s bone as the measurement sees it: head -> the next mapped
    bone's head, else head -> tail; None where the role is not mapped."""
    bone = bone_map.get(role)
    if not bone or bone not in obj.data.bones:
        return None
    head = _head(obj, bone)
    end = _joint_head(obj, bone_map, (next_role,)) if next_role else None
    if end is None:
        end = np.array(obj.matrix_world @ obj.data.bones[bone].tail_local)
    return float(np.linalg.norm(end - head))


def keypoints_world(seq: KeypointSequence, obj: Any, bone_map: dict[str, str]) -> np.ndarray:
    """(T, 50, 3) world positions of the keypoints fitted to the rig, as a TD would place them.

    Body (neck, face, shoulders): centred per frame on the mid-shoulders, scaled to the rig's
    shoulder width and put on the rig's mid-shoulders, so the shoulders sit on the rig's.
    Arms and fingers: rebuilt segment by segment with the rig's bone lengths and the signer's
    directions, the arm hung from where the rig's upper-arm head is once the clavicle tracks
    the shoulder, each hand from its arm's wrist target. So every target is reachable, IK
    with the elbow as pole can land the elbow on the elbow empty, and no keypoint direction
    changes. A segment the rig lacks a bone for is scaled uniformly (the rig's upper-arm +
    forearm length over the signer's, or wrist -> middle-finger root for the hand)."""
    frame = rig_frame(obj, bone_map)
    anchor, scale = frame.origin, frame.scale
    joints = seq.joints.astype(np.float64) @ frame.rotation.T
    mid = (joints[:, L_SHOULDER] + joints[:, R_SHOULDER]) / 2
    width = _median_length(joints[:, L_SHOULDER] - joints[:, R_SHOULDER])
    points = anchor + (joints - mid[:, None]) * (scale / max(width, 1e-9))
    for side in ("left", "right"):
        shoulder, elbow, wrist = ARM_JOINTS[side]
        upper, fore = bone_map.get(f"{side}_upper_arm"), bone_map.get(f"{side}_forearm")
        if not (upper and fore):
            continue
        hand_role = f"{side}_hand" if f"{side}_hand" in bone_map else None
        len_upper = _bone_span(obj, bone_map, f"{side}_upper_arm", f"{side}_forearm")
        len_fore = _bone_span(obj, bone_map, f"{side}_forearm", hand_role)
        src_arm = (_median_length(joints[:, elbow] - joints[:, shoulder])
                   + _median_length(joints[:, wrist] - joints[:, elbow]))
        k_arm = (len_upper + len_fore) / max(src_arm, 1e-9)
        root = _clavicle_carry(obj, bone_map, side, points[:, shoulder], _head(obj, upper))
        points[:, elbow] = _extend(root, joints[:, shoulder], joints[:, elbow], len_upper, k_arm)
        points[:, wrist] = _extend(points[:, elbow], joints[:, elbow], joints[:, wrist],
                                   len_fore, k_arm)
        # the hand: its own wrist point on the arm's wrist target, then each finger chain
        h0 = hand_joint(side, 0)
        w_rig = _head(obj, bone_map[hand_role]) if hand_role else None
        knuckle = _joint_head(obj, bone_map, (f"{side}_middle_1",))  # starts at point 9
        k_hand = k_arm
        if w_rig is not None and knuckle is not None and np.linalg.norm(knuckle - w_rig) > 1e-6:
            k_hand = float(np.linalg.norm(knuckle - w_rig)) / max(
                _median_length(joints[:, hand_joint(side, 9)] - joints[:, h0]), 1e-9)
        points[:, h0] = points[:, wrist]
        for finger, chain in FINGER_CHAINS.items():
            local = (0,) + chain
            roles = [f"{side}_{finger}_{k}" for k in range(4)]
            for k in range(4):
                a, b = hand_joint(side, local[k]), hand_joint(side, local[k + 1])
                if k == 0:  # wrist -> finger root: the rig's hand head -> finger_1 head
                    root_head = _joint_head(obj, bone_map, (roles[1],))
                    length = (float(np.linalg.norm(root_head - w_rig))
                              if root_head is not None and w_rig is not None else None)
                else:
                    length = _bone_span(obj, bone_map, roles[k],
                                        roles[k + 1] if k < 3 else None)
                points[:, b] = _extend(points[:, a], joints[:, a], joints[:, b], length, k_hand)
    return points


def _make_empties(points: np.ndarray, start_frame: int) -> list[Any]:
    """One empty per keypoint of (T, 50, 3) `points`, its location keyed on every frame."""
    collection = bpy.data.collections.new("Blender route keypoints")
    bpy.context.scene.collection.children.link(collection)
    frames = start_frame + np.arange(points.shape[0], dtype=np.float64)
    empties = []
    for j in range(points.shape[1]):
        empty = bpy.data.objects.new(f"kp_{j:02d}", None)
        empty.empty_display_size = 0.01
        collection.objects.link(empty)
        action = bpy.data.actions.new(f"kp_{j:02d}")
        writer = act.ActionWriter(action, empty)
        for k in range(3):
            act.write_keys(writer.fcurve("location", k), frames, points[:, j, k], "LINEAR")
        act.assign_action(empty, action, writer.slot)
        empties.append(empty)
    return empties


def aim_points(points: np.ndarray, bone_map: dict[str, str], reach: float) -> np.ndarray:
    """A copy of (T, 50, 3) `points` in which the joint each hand or finger bone Damped-Tracks
    (a -> b) is moved `reach` out along the keypoint direction a -> b from a. Damped Track only
    sets a direction, and from far away the millimetres between the rig's knuckles and the
    signer's no longer tilt it (a 1 cm offset turns a finger by 0.3 deg at 2 m, ~20 deg at
    3 cm). Each such joint ends exactly one tracked bone (the hand and a metacarpal aim at the
    middle-finger root along the same ray), and none is an IK target, so nothing else moves."""
    out = points.copy()
    for role in bone_map:
        joints = roles.role_segment(role)
        if joints is None or role.endswith(("_shoulder", "_upper_arm", "_forearm")):
            continue
        a, b = joints
        seg = points[:, b] - points[:, a]
        norm = np.linalg.norm(seg, axis=-1, keepdims=True)
        out[:, b] = points[:, a] + reach * seg / np.where(norm > 1e-12, norm, 1.0)
    return out


def _signed_angle(u: mathutils.Vector, v: mathutils.Vector, normal: mathutils.Vector) -> float:
    angle = u.angle(v)
    # Blender's pole angle turns the other way round the chain axis than u -> v
    return -angle if normal.dot(u.cross(v)) > 0 else angle


def pole_angle(obj: Any, upper: str, lower: str) -> float:
    """The IK pole angle that leaves the rest pose as it is when the pole sits on the elbow."""
    base, ik = obj.data.bones[upper], obj.data.bones[lower]
    chain = ik.tail_local - base.head_local
    pole_normal = chain.cross(ik.head_local - base.head_local)
    if pole_normal.length < 1e-8:  # straight rest arm: the usual -90 degrees
        return -math.pi / 2
    projected = pole_normal.cross(base.tail_local - base.head_local)
    base_x = base.matrix_local.to_3x3().col[0]
    return _signed_angle(base_x, projected, base.tail_local - base.head_local)


def _ik_chain_count(obj: Any, upper: str, lower: str) -> int:
    count, bone = 1, obj.data.bones[lower]
    while bone.parent is not None and bone.name != upper:
        bone, count = bone.parent, count + 1
    if bone.name != upper:
        raise RuntimeError(f"{upper!r} is no ancestor of {lower!r}: no IK chain")
    return count


def add_constraints(obj: Any, bone_map: dict[str, str], empties: list[Any]) -> list[str]:
    """IK + pole on the arms, Damped Track elsewhere; returns the constrained bones."""
    constrained = []
    for side in ("left", "right"):
        shoulder, elbow, wrist = ARM_JOINTS[side]
        upper, lower = bone_map.get(f"{side}_upper_arm"), bone_map.get(f"{side}_forearm")
        if upper and lower:
            ik = obj.pose.bones[lower].constraints.new("IK")
            ik.target, ik.pole_target = empties[wrist], empties[elbow]
            ik.pole_angle = pole_angle(obj, upper, lower)
            ik.chain_count = _ik_chain_count(obj, upper, lower)
            constrained += [upper, lower]
    for role, bone in bone_map.items():
        if role.endswith(("_upper_arm", "_forearm")):
            continue
        joints = roles.role_segment(role)
        if joints is None or bone not in obj.pose.bones:
            continue
        track = obj.pose.bones[bone].constraints.new("DAMPED_TRACK")
        track.target = empties[joints[1]]
        constrained.append(bone)
    return constrained


def bake_visual(obj: Any, bones: list[str], frame_start: int, frame_end: int) -> Any:
    """`bpy.ops.nla.bake` of the constrained bones, visual keying, constraints removed."""
    view_layer = bpy.context.view_layer
    for other in view_layer.objects.selected[:]:
        other.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj
    with bpy.context.temp_override(active_object=obj, object=obj, selected_objects=[obj]):
        bpy.ops.object.mode_set(mode="POSE")
        for pose_bone in obj.pose.bones:
            # 5.0 selects pose bones; 4.x selects the armature's bones
            owner = pose_bone if hasattr(pose_bone, "select") else pose_bone.bone
            owner.select = pose_bone.name in bones
        bpy.ops.nla.bake(frame_start=frame_start, frame_end=frame_end, only_selected=True,
                         visual_keying=True, clear_constraints=True, use_current_action=False,
                         bake_types={"POSE"})
        bpy.ops.object.mode_set(mode="OBJECT")
    return obj.animation_data.action


def remove_helpers(empties: list[Any]) -> None:
    """Delete the keypoint empties, their location actions and their collection (what a TD
    does once the bake is done; the baked action does not need them)."""
    collections = {c for e in empties for c in e.users_collection}
    actions = [e.animation_data.action for e in empties
               if e.animation_data is not None and e.animation_data.action is not None]
    bpy.data.batch_remove(empties + actions)
    for collection in collections:
        if collection.name.startswith("Blender route keypoints") and not collection.objects:
            bpy.data.collections.remove(collection)


def blender_route(seq: KeypointSequence, obj: Any, bone_map: dict[str, str], *,
                  start_frame: int = 1) -> Any:
    """The whole baseline, keypoints in memory -> baked action on `obj`, helpers removed."""
    for pose_bone in obj.pose.bones:  # Rigify: drive the FK controls (IK_FK = 1 is FK)
        if "IK_FK" in pose_bone.keys():
            pose_bone["IK_FK"] = 1.0
    points = keypoints_world(seq, obj, bone_map)
    points = aim_points(points, bone_map, reach=AIM_REACH * rig_frame(obj, bone_map).scale)
    empties = _make_empties(points, start_frame)
    bones = add_constraints(obj, bone_map, empties)
    action = bake_visual(obj, bones, start_frame, start_frame + seq.num_frames - 1)
    remove_helpers(empties)
    return action


def direction_errors(obj: Any, bone_map: dict[str, str], seq: KeypointSequence, *,
                     start_frame: int = 1) -> tuple[np.ndarray, list[str]]:
    """(T, R) degrees between each measured bone's direction on the evaluated rig and the
    keypoint direction of its role (NaN where a keypoint is missing); and the R roles.

    A bone's direction is its posed head -> its rest "effective end" (the head of the next
    mapped bone of the chain, else its only offset child's head, else its tail: importers
    invent tails) carried rigidly by the bone's own evaluated matrix."""
    from signgen.app.blender.blender_rig import rig_from_armature
    rig = rig_from_armature(obj)
    segs = roles.measured_segments(bone_map)  # as scripts/measure_retarget_accuracy.py
    ends = []
    for role, nxt, _, _ in segs:
        bone = bone_map[role]
        end_rest = rig.effective_end(bone, bone_map[nxt] if nxt else None)
        local = np.linalg.inv(rig.bones[bone].matrix) @ np.append(end_rest, 1.0)
        ends.append(mathutils.Vector(local[:3]))
    target = seq.joints.astype(np.float64) @ rig_frame(obj, bone_map).rotation.T
    mask = seq.mask
    scene = bpy.context.scene
    errors = np.full((seq.num_frames, len(segs)), np.nan)
    for t in range(seq.num_frames):
        scene.frame_set(start_frame + t)
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        world = evaluated.matrix_world
        for r, (role, _, a, b) in enumerate(segs):
            if not (mask[t, a] and mask[t, b]):
                continue
            matrix = world @ evaluated.pose.bones[bone_map[role]].matrix
            have = np.array(matrix @ ends[r]) - np.array(matrix.translation)
            want = target[t, b] - target[t, a]
            denom = np.linalg.norm(have) * np.linalg.norm(want)
            if denom > 1e-12:
                errors[t, r] = math.degrees(math.acos(np.clip(np.dot(have, want) / denom,
                                                              -1.0, 1.0)))
    return errors, [role for role, *_ in segs]


def evaluated_matrices(obj: Any, bones: list[str], frames: int, *, start_frame: int = 1
                       ) -> dict[str, np.ndarray]:
    """bone -> (T, 4, 4) WORLD matrices of the depsgraph-evaluated pose bones, frame by frame
    of the scene's action (what the fidelity measurement reads)."""
    scene = bpy.context.scene
    out = {b: np.empty((frames, 4, 4)) for b in bones}
    for t in range(frames):
        scene.frame_set(start_frame + t)
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        world = np.array(evaluated.matrix_world)
        for b in bones:
            out[b][t] = world @ np.array(evaluated.pose.bones[b].matrix)
    return out
