"""The benchmark's baseline (bench/blender_route.py) is a sound Blender route: the keypoints are
fitted to the rig's proportions without changing their directions, the computed IK pole angle
keeps the rest pose, and the route bakes a real sequence into a new action that follows it."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import blender_route as route  # noqa: E402

from signgen.core import roles  # noqa: E402
from signgen.core.io.skels import read_skels  # noqa: E402
from signgen.core.skeleton import ARM_JOINTS, FINGER_CHAINS, hand_joint  # noqa: E402
from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.rigs.presets import detect_preset  # noqa: E402


@pytest.fixture
def mpfb(shared_rigs: Path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    yield obj, detect_preset(rig_from_armature(obj)).mapped
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_pole_angle_keeps_the_rest_pose(mpfb):
    obj, bone_map = mpfb
    for side in ("l", "r"):
        upper, lower = f"upperarm_{side}", f"lowerarm_{side}"
        rest = {b: obj.data.bones[b].matrix_local.copy() for b in (upper, lower)}
        target = bpy.data.objects.new("target", None)
        pole = bpy.data.objects.new("pole", None)
        for empty in (target, pole):
            bpy.context.scene.collection.objects.link(empty)
        target.location = obj.matrix_world @ obj.data.bones[lower].tail_local
        pole.location = obj.matrix_world @ obj.data.bones[lower].head_local  # the elbow
        ik = obj.pose.bones[lower].constraints.new("IK")
        ik.target, ik.pole_target, ik.chain_count = target, pole, 2
        ik.pole_angle = route.pole_angle(obj, upper, lower)
        bpy.context.view_layer.update()
        for b in (upper, lower):
            posed = obj.pose.bones[b].matrix.to_quaternion()
            angle = posed.rotation_difference(rest[b].to_quaternion()).angle
            assert min(angle, 2 * np.pi - angle) < np.radians(1.0), (b, np.degrees(angle))
        obj.pose.bones[lower].constraints.remove(ik)
        bpy.data.objects.remove(target)
        bpy.data.objects.remove(pole)


def test_blender_route_bakes_a_new_action(mpfb, shared_data):
    obj, bone_map = mpfb
    seq = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[1].slice_frames(0, 20)
    rest_errors, _ = route.direction_errors(obj, bone_map, seq)  # the unposed rig
    action = route.blender_route(seq, obj, bone_map)
    assert action is not None and action.frame_range[1] >= 20
    assert not any(pb.constraints for pb in obj.pose.bones)  # baked, constraints cleared
    errors, roles = route.direction_errors(obj, bone_map, seq)
    assert errors.shape == (20, len(roles)) and len(roles) >= 30
    arms = [i for i, r in enumerate(roles) if r.endswith(("upper_arm", "forearm"))]
    fingers = [i for i in range(len(roles)) if i not in arms]
    assert np.nanmedian(rest_errors) > 30.0  # the unposed rig is far off (measured 65 deg)
    # Arm targets rebuilt with the rig's lengths: IK with the elbow as pole lands the elbow on
    # the elbow empty. Measured on these 20 frames: arms 0.005 deg median, 0.02 max.
    assert np.nanmax(errors[:, arms]) < 0.5
    # Fingers Damped-Track far aim targets, so the rig's knuckle layout barely tilts them.
    # Measured: 0.8 deg median, 2.3 deg p95, 5.2 deg max.
    assert np.nanmedian(errors[:, fingers]) < 2.0
    assert np.nanpercentile(errors[:, fingers], 95) < 5.0


def test_keypoints_fitted_to_the_rig_keep_their_directions(mpfb, shared_data):
    obj, bone_map = mpfb
    seq = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[1].slice_frames(0, 20)
    points = route.keypoints_world(seq, obj, bone_map)
    source = seq.joints.astype(np.float64) @ route.rig_frame(obj, bone_map).rotation.T
    world = obj.matrix_world
    for side, s in (("left", "l"), ("right", "r")):
        shoulder, elbow, wrist = ARM_JOINTS[side]
        heads = {b: np.array(world @ obj.data.bones[b].head_local)
                 for b in (f"upperarm_{s}", f"lowerarm_{s}", f"hand_{s}")}
        rig_upper = np.linalg.norm(heads[f"lowerarm_{s}"] - heads[f"upperarm_{s}"])
        rig_fore = np.linalg.norm(heads[f"hand_{s}"] - heads[f"lowerarm_{s}"])
        # the arm hangs from where the clavicle's Damped Track carries the upper-arm head
        root = route._clavicle_carry(obj, bone_map, side, points[:, shoulder],
                                     heads[f"upperarm_{s}"])
        assert np.median(np.linalg.norm(root - heads[f"upperarm_{s}"], axis=1)) < 0.05
        np.testing.assert_allclose(np.linalg.norm(points[:, elbow] - root, axis=1),
                                   rig_upper, rtol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(points[:, wrist] - points[:, elbow], axis=1),
                                   rig_fore, rtol=1e-6)
        start = {shoulder: root}
        segments = [(shoulder, elbow), (elbow, wrist)] + [
            (hand_joint(side, a), hand_joint(side, b))
            for chain in FINGER_CHAINS.values() for a, b in zip((0,) + chain, chain)]
        for a, b in segments:
            have = points[:, b] - start.get(a, points[:, a])
            want = source[:, b] - source[:, a]
            cos = np.sum(have * want, axis=1) / (np.linalg.norm(have, axis=1)
                                                 * np.linalg.norm(want, axis=1))
            assert np.all(cos > 1 - 1e-9), (side, a, b)
        # finger bones get the rig's lengths too (index: metacarpal-less MPFB, 3 phalanges)
        idx = [hand_joint(side, k) for k in FINGER_CHAINS["index"]]
        phal = [f"index_0{k}_{s}" for k in (1, 2, 3)]
        for k in range(2):
            want_len = np.linalg.norm(np.array(world @ obj.data.bones[phal[k + 1]].head_local)
                                      - np.array(world @ obj.data.bones[phal[k]].head_local))
            np.testing.assert_allclose(np.linalg.norm(points[:, idx[k + 1]] - points[:, idx[k]],
                                                      axis=1), want_len, rtol=1e-6)
        # each hand hangs from its arm's wrist target
        np.testing.assert_allclose(points[:, hand_joint(side, 0)], points[:, wrist])
    # far aim targets: the same rays, `reach` long, for every mapped hand/finger bone; body
    # and arm (IK) targets, and joints no bone aims at, untouched
    aimed = route.aim_points(points, bone_map, reach=2.0)
    np.testing.assert_array_equal(aimed[:, :8], points[:, :8])
    tracked = [roles.role_segment(r) for r in bone_map
               if r.endswith("_hand") or r.split("_")[1:2] in [[f] for f in FINGER_CHAINS]]
    tracked = [joints for joints in tracked if joints is not None]  # fingertips track nothing
    assert len(tracked) >= 30
    for a, b in tracked:
        have, want = aimed[:, b] - points[:, a], points[:, b] - points[:, a]
        np.testing.assert_allclose(np.linalg.norm(have, axis=1), 2.0, rtol=1e-9)
        np.testing.assert_allclose(have / 2.0, want / np.linalg.norm(want, axis=1,
                                                                     keepdims=True), atol=1e-9)
    untouched = sorted(set(range(8, 50)) - {b for _, b in tracked})
    assert untouched  # the hand roots, and wrist -> knuckle joints of metacarpal-less MPFB
    np.testing.assert_array_equal(aimed[:, untouched], points[:, untouched])
