"""The primal skeleton's structure, frames and the kinematic measurements on hand-made poses."""
from __future__ import annotations

import numpy as np

from signgen.core import kinematics as kin
from signgen.core import skeleton as sk


def test_fifty_joints_with_a_single_root_tree():
    assert len(sk.JOINT_NAMES) == sk.NUM_JOINTS == 50
    assert list(sk.PARENTS).count(-1) == 1 and sk.PARENTS[sk.NECK] == -1
    for joint in range(sk.NUM_JOINTS):  # every joint reaches the neck
        seen, j = set(), joint
        while j != -1:
            assert j not in seen
            seen.add(j)
            j = int(sk.PARENTS[j])
    assert sk.PARENTS[sk.LEFT_HAND_START] == sk.L_WRIST
    assert sk.PARENTS[sk.RIGHT_HAND_START] == sk.R_WRIST
    assert sk.NUM_BONES == 47  # 49 links less the two zero-length wrist links


def test_mirror_is_an_involution_that_swaps_sides():
    assert (sk.MIRROR_INDEX[sk.MIRROR_INDEX] == np.arange(50)).all()
    for left, right in sk.LEFT_RIGHT_PAIRS:
        assert sk.JOINT_NAMES[left].replace("left_", "right_") == sk.JOINT_NAMES[right]
    pose = np.random.default_rng(0).normal(size=(4, 50, 3))
    assert np.allclose(sk.mirror_sagittal(sk.mirror_sagittal(pose)), pose)


def test_blender_axes_round_trip_and_orientation():
    up, left, forward = np.eye(3)[1], np.eye(3)[0], np.eye(3)[2]
    assert np.allclose(sk.canonical_to_blender(up), [0, 0, 1])
    assert np.allclose(sk.canonical_to_blender(forward), [0, -1, 0])  # characters face -Y
    assert np.allclose(sk.canonical_to_blender(left), [1, 0, 0])
    pts = np.random.default_rng(1).normal(size=(5, 3))
    assert np.allclose(sk.blender_to_canonical(sk.canonical_to_blender(pts)), pts)


def _straight_pose() -> np.ndarray:
    """Both arms straight out sideways, hands flat, palms down, fingers straight."""
    j = np.zeros((50, 3))
    j[sk.NOSE] = [0, 0.3, 0.05]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        shoulder, elbow, wrist = sk.ARM_JOINTS[side]
        j[shoulder] = [0.5 * sign, 0, 0]
        j[elbow] = [1.3 * sign, 0, 0]
        j[wrist] = [2.0 * sign, 0, 0]
        root = sk.HAND_START[side]
        j[root] = j[wrist]
        for k, finger in enumerate(sk.FINGERS):
            z = -0.06 * (k - 2)  # thumbs forward: the index sits in front of the pinky
            for step, local in enumerate(sk.FINGER_CHAINS[finger]):
                j[root + local] = [(2.1 + 0.05 * step) * sign, 0, z]
    return j


def test_angles_of_a_straight_pose_and_a_right_angle_elbow():
    pose = _straight_pose()
    angles = kin.joint_angles(pose)
    elbow = kin.ANGLE_NAMES.index("left_elbow_flexion")
    assert abs(angles[elbow]) < 1e-6
    bent = pose.copy()
    # fold the left forearm (and hand) 90 degrees forward around the elbow
    e = bent[sk.L_ELBOW].copy()
    for j in [sk.L_WRIST] + list(range(sk.LEFT_HAND_START, sk.LEFT_HAND_START + 21)):
        d = bent[j] - e
        bent[j] = e + np.array([0.0, d[1], d[0]])
    assert np.isclose(kin.joint_angles(bent)[elbow], 90.0)


def test_wrist_flexion_sign_and_size():
    pose = _straight_pose()
    side = "right"
    root = sk.HAND_START[side]
    _, _, palmar = kin.palm_frame(pose, side)
    assert np.allclose(palmar, [0, -1, 0])  # palms down
    assert np.allclose(kin.palm_frame(pose, "left")[2], [0, -1, 0])
    wrist = pose[root].copy()
    angle = np.radians(30)
    along = (pose[root + 9] - wrist) / np.linalg.norm(pose[root + 9] - wrist)
    flexed = pose.copy()
    for local in range(1, 21):  # rotate the hand towards its palm around the radial axis
        d = pose[root + local] - wrist
        a, p = d @ along, d @ palmar
        rest = d - a * along - p * palmar
        flexed[root + local] = wrist + rest + (a * np.cos(angle) - p * np.sin(angle)) * along \
            + (a * np.sin(angle) + p * np.cos(angle)) * palmar
    column = kin.ANGLE_NAMES.index("right_wrist_flexion")
    assert np.isclose(kin.joint_angles(flexed)[column], 30.0, atol=1e-6)


def test_bone_lengths_reference_is_the_median_of_seen_frames():
    poses = np.stack([_straight_pose()] * 5)
    poses[2, sk.L_ELBOW, 0] += 0.4  # one outlier frame
    mask = np.ones((5, 50), bool)
    ref = kin.reference_bone_lengths(poses, mask)
    upper_arm = sk.BONES.index((sk.L_SHOULDER, sk.L_ELBOW))
    assert np.isclose(ref[upper_arm], 0.8)
    mask[:, sk.L_ELBOW] = False
    assert np.isnan(kin.reference_bone_lengths(poses, mask)[upper_arm])


def test_symmetry_error_zero_for_mirrored_pose():
    pose = _straight_pose()
    assert kin.symmetry_error(pose).max() < 1e-9
    pose[sk.R_WRIST, 1] += 0.1
    err = kin.symmetry_error(pose)
    assert np.isclose(err[sk.R_WRIST], 0.1) and np.isclose(err[sk.L_WRIST], 0.1)


def test_angle_violations_measure_degrees_outside():
    angles = np.zeros(kin.NUM_ANGLES)
    elbow = kin.ANGLE_NAMES.index("right_elbow_flexion")
    angles[elbow] = 160.0
    violations = kin.angle_violations(angles)
    assert np.isclose(violations[elbow], 10.0)
    refined = kin.refine_limits(np.full((10, kin.NUM_ANGLES), 170.0))
    assert refined[elbow, 1] >= 170.0


def test_wrist_deviation_sign_and_size():
    """Bending the hand towards the thumb (radial) is positive deviation."""
    pose = _straight_pose()
    side = "left"
    root = sk.HAND_START[side]
    along, radial, _ = kin.palm_frame(pose, side)
    wrist = pose[root].copy()
    angle = np.radians(15)
    deviated = pose.copy()
    for local in range(1, 21):
        d = pose[root + local] - wrist
        a, r = d @ along, d @ radial
        rest = d - a * along - r * radial
        deviated[root + local] = wrist + rest + (a * np.cos(angle) - r * np.sin(angle)) * along \
            + (a * np.sin(angle) + r * np.cos(angle)) * radial
    column = kin.ANGLE_NAMES.index("left_wrist_deviation")
    assert np.isclose(kin.joint_angles(deviated)[column], 15.0, atol=1e-6)
    assert np.isclose(kin.joint_angles(pose)[column], 0.0, atol=1e-6)


def test_finger_and_thumb_joint_angles_are_per_joint():
    """Curl one joint of the right index and the thumb IP: only that angle changes, by the curl."""
    pose = _straight_pose()
    root = sk.HAND_START["right"]
    _, _, palmar = kin.palm_frame(pose, "right")

    def curl(joints, pivot_local, tail_locals, degrees):
        out = joints.copy()
        pivot = joints[root + pivot_local]
        axis = np.cross(joints[root + pivot_local] - joints[root + pivot_local - 1], palmar)
        axis /= np.linalg.norm(axis)
        a = np.radians(degrees)
        for local in tail_locals:
            d = joints[root + local] - pivot
            out[root + local] = pivot + d * np.cos(a) + np.cross(axis, d) * np.sin(a) \
                + axis * (axis @ d) * (1 - np.cos(a))
        return out

    before = kin.joint_angles(pose)
    curled = curl(pose, 6, (7, 8), 40.0)  # index PIP: the middle and distal phalanx turn
    after = kin.joint_angles(curled)
    pip = kin.ANGLE_NAMES.index("right_index_pip")
    assert np.isclose(after[pip], 40.0, atol=1e-6)
    changed = {kin.ANGLE_NAMES[i] for i in np.flatnonzero(~np.isclose(after, before, atol=1e-6))}
    assert changed == {"right_index_pip"}
    thumb = curl(pose, 3, (4,), 25.0)  # thumb IP
    assert np.isclose(kin.joint_angles(thumb)[kin.ANGLE_NAMES.index("right_thumb_ip")], 25.0)
    assert kin.ANGLE_JOINTS[kin.ANGLE_NAMES.index("right_thumb_ip")] == root + 3
