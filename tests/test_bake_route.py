"""The benchmark's baseline (bench/blender_route.py) is a sound Blender route: the computed IK
pole angle keeps the rest pose, and the route bakes a real sequence into a new action."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import blender_route as route  # noqa: E402

from signgen.core.io.skels import read_skels  # noqa: E402
from signgen.rigs.blender_rig import rig_from_armature  # noqa: E402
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
    # IK with the elbow as pole follows the signer's arms (not exactly: the rig's arm
    # proportions differ from the signer's, so the wrist target bends the elbow differently).
    # Measured: 65 deg unposed -> 31 deg baked on these 20 frames.
    assert np.nanmedian(errors[:, arms]) < 0.6 * np.nanmedian(rest_errors[:, arms])
