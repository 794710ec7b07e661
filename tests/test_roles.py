"""core.roles: the one joint <-> rig-role map and the canonical frame on a rig."""
from __future__ import annotations

import numpy as np
import pytest

from signgen.core import roles
from signgen.core.skeleton import (ARM_JOINTS, FINGER_CHAINS, HAND_START, JOINT_INDEX, NECK,
                                   NOSE, SIDES)
from signgen.rigs.presets import load_presets


@pytest.fixture(scope="module")
def preset_maps() -> dict[str, dict[str, str]]:
    return {p.name: dict(p.bone_map) for p in load_presets()}


def test_neck_and_nose_have_no_point_on_any_rig(preset_maps):
    for bone_map in preset_maps.values():
        assert NECK not in roles.joint_points(bone_map) and NOSE not in roles.joint_points(bone_map)
        bones = roles.bone_for_joint(bone_map)
        assert "neck" not in bones
        if "head" in bone_map:
            assert bones["nose"] == bone_map["head"]  # the head carries the nose


def test_a_bone_starts_at_the_joint_its_segment_starts_at(preset_maps):
    """The two tables agree: where role r points from joint a, joint a is r's head (for the
    bones that start at a skeleton joint: upper arm, forearm, hand, phalanges 1-3)."""
    checked = 0
    for bone_map in preset_maps.values():
        points = roles.joint_points(bone_map)
        for role, bone in bone_map.items():
            segment = roles.role_segment(role)
            if segment is None or role.endswith(("_shoulder", "_0")):
                continue  # clavicles and metacarpals start off the skeleton's joints
            assert points[segment[0]] == (bone, "head"), (role, points.get(segment[0]))
            checked += 1
    assert checked > 200


def test_finger_tips_and_wrists_fall_back_to_tails():
    side = "left"
    root = HAND_START[side]
    tip = root + FINGER_CHAINS["index"][3]
    three = {f"{side}_index_{k}": f"idx{k}" for k in (1, 2, 3)}
    assert roles.joint_points(three)[tip] == ("idx3", "tail")
    assert roles.joint_points({**three, f"{side}_index_4": "idx4"})[tip] == ("idx4", "head")
    arm = {f"{side}_upper_arm": "ua", f"{side}_forearm": "fa"}
    points = roles.joint_points(arm)
    assert points[ARM_JOINTS[side][2]] == points[root] == ("fa", "tail")
    # the tip's bone (for highlighting) is the last phalanx, never the tip bone
    assert roles.bone_for_joint({**three, f"{side}_index_4": "idx4"})["left_hand_index_tip"] \
        == "idx3"


def test_measured_segments_cover_arms_and_fingers(preset_maps):
    mixamo = next(m for name, m in preset_maps.items() if "Mixamo" in name)
    segments = roles.measured_segments(mixamo)
    by_role = {role: (nxt, a, b) for role, nxt, a, b in segments}
    for side in SIDES:
        s, e, w = ARM_JOINTS[side]
        assert by_role[f"{side}_upper_arm"] == (f"{side}_forearm", s, e)
        assert by_role[f"{side}_forearm"] == (f"{side}_hand", e, w)
    assert by_role["left_index_1"][1:] == (JOINT_INDEX["left_hand_index_mcp"],
                                          JOINT_INDEX["left_hand_index_pip"])
    assert len(segments) == len({r for r, *_ in segments}) >= 30


def test_shoulder_frame_is_the_canonical_frame_on_the_rig():
    left, right = np.array([0.3, 0.1, 1.5]), np.array([-0.1, 0.1, 1.5])
    frame = roles.shoulder_frame(left, right, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(frame.to_space([[0.5, 0, 0], [-0.5, 0, 0]]), [left, right])
    assert frame.scale == pytest.approx(0.4)
    np.testing.assert_allclose(frame.rotation.T @ frame.rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame.rotation) == pytest.approx(1.0)
    # canonical +Y is the world up, canonical +Z (forward) is -Y: Blender's front view
    np.testing.assert_allclose(frame.rotation[:, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(frame.rotation[:, 2], [0, -1, 0], atol=1e-12)
    points = np.random.default_rng(0).normal(size=(7, 3))
    np.testing.assert_allclose(frame.to_canonical(frame.to_space(points)), points, atol=1e-12)
    matrix = np.eye(4)
    matrix[:3, :3] *= 2.0
    matrix[:3, 3] = [1.0, 2.0, 3.0]
    moved = frame.transformed(matrix)
    np.testing.assert_allclose(moved.to_space(points), frame.to_space(points) * 2 + [1, 2, 3])
    with pytest.raises(ValueError, match="coincide"):
        roles.shoulder_frame(left, left, np.array([0.0, 0.0, 1.0]))
