"""Pure tests of rigs.solver on a synthetic humanoid rig and real PHOENIX14T keypoints."""
from __future__ import annotations

import numpy as np
import pytest

from signgen.core import roles
from signgen.core.io import load_keypoints
from signgen.core.skeleton import ARM_JOINTS, FINGER_CHAINS, HAND_START, canonical_to_blender
from signgen.rigs.ik import matrix_to_euler_xyz, quaternion_to_matrix, rotation_angle, two_bone_ik
from signgen.rigs.rig_model import Rig, RigError, axis_angle_matrix
from signgen.rigs.solver import RetargetOptions, fill_masked, quaternion_pairs, retarget

FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def synthetic_rig(arm_drop_deg: float = 40.0, roll: float = 0.3) -> tuple[Rig, dict[str, str]]:
    """A small human: spine, neck, head, clavicles, arms dropped `arm_drop_deg` below
    horizontal (A-pose), 3-bone fingers; bones rolled so rolls matter. Facing -Y, Z up."""
    bones, bone_map = [], {}

    def add(name, parent, head, tail, role=None):
        bones.append({"name": name, "parent": parent, "head": list(head), "tail": list(tail),
                      "roll": roll})
        if role:
            bone_map[role] = name

    add("hips", None, (0, 0, 1.0), (0, 0, 1.2))
    add("chest", "hips", (0, 0, 1.2), (0, 0, 1.45))
    add("neck", "chest", (0, 0, 1.45), (0, -0.02, 1.55), "neck")
    add("head", "neck", (0, -0.02, 1.55), (0, -0.02, 1.75), "head")
    drop = np.radians(arm_drop_deg)
    for side, sx in (("left", 1.0), ("right", -1.0)):
        s = side[0].upper()
        arm = np.array([sx * np.cos(drop), 0.0, -np.sin(drop)])
        sh = np.array([sx * 0.18, 0.0, 1.42])
        add(f"clav.{s}", "chest", (sx * 0.02, 0, 1.42), sh, f"{side}_shoulder")
        el = sh + 0.28 * arm + np.array([0, 0.02, 0])
        wr = el + 0.25 * arm
        add(f"uarm.{s}", f"clav.{s}", sh, el, f"{side}_upper_arm")
        add(f"farm.{s}", f"uarm.{s}", el, wr, f"{side}_forearm")
        # invented tail (not at the knuckles) like glTF importers do
        add(f"hand.{s}", f"farm.{s}", wr, wr + 0.03 * arm, f"{side}_hand")
        side_dir = np.array([0, -1.0, 0])     # palm down: thumb forward (-Y)
        for k, finger in enumerate(FINGERS):
            offset = (1.5 - k) * 0.02 * side_dir
            base = wr + (0.04 if finger == "thumb" else 0.09) * arm + offset * (2 if finger == "thumb" else 1)
            parent = f"hand.{s}"
            for j in range(1, 4):
                tip = base + 0.03 * arm
                add(f"{finger}{j}.{s}", parent, base, tip, f"{side}_{finger}_{j}")
                parent, base = f"{finger}{j}.{s}", tip
    return Rig.from_dict({"name": "synthetic", "bones": bones}), bone_map


@pytest.fixture(scope="module")
def phoenix(shared_data):
    return load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[:2]


def direction_errors(rig, bone_map, seq, result):
    """Degrees between each posed bone (FK of the result) and its keypoint segment."""
    posed = rig.pose(result.basis_matrices(), frames=seq.num_frames)
    src = canonical_to_blender(seq.joints)
    errs = []
    for role, nxt, a, b in roles.measured_segments(bone_map):
        bone = bone_map[role]
        rest = rig.bones[bone]
        end_rest = rig.effective_end(bone, bone_map.get(nxt) if nxt else None)
        local = np.linalg.inv(rest.matrix) @ np.append(end_rest, 1)
        end = (posed[bone] @ local)[:, :3]
        got = end - posed[bone][:, :3, 3]
        want = src[:, b] - src[:, a]
        cos = np.sum(got * want, -1) / np.linalg.norm(got, axis=-1) / np.linalg.norm(want, axis=-1)
        errs.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.concatenate(errs)


def test_bone_directions_match_the_data_exactly(phoenix):
    rig, bone_map = synthetic_rig()
    for seq in phoenix:
        result = retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="direction"))
        err = direction_errors(rig, bone_map, seq, result)
        assert np.median(err) < 0.5 and np.percentile(err, 95) < 2.0, (np.median(err), err.max())
        assert result.fitted_joints.shape == (seq.num_frames, 50, 3)
        for q in result.rotations.values():
            assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
            assert (np.sum(q[1:] * q[:-1], axis=1) >= 0).all(), "quaternions must be sign-continuous"
        assert not result.locations, "a proper hierarchy needs no bone locations"


def test_fitted_arm_has_the_rig_lengths(phoenix):
    rig, bone_map = synthetic_rig()
    result = retarget(phoenix[0], rig, bone_map)
    j = result.fitted_joints
    s, e, w = ARM_JOINTS["left"]
    upper = np.linalg.norm(j[:, e] - j[:, s], axis=-1)
    rest = np.linalg.norm(rig.bones["farm.L"].head - rig.bones["uarm.L"].head)
    assert np.allclose(upper, rest, rtol=1e-6)
    # shoulders stay on the rig's shoulders (clavicles only shrug a little)
    assert np.linalg.norm(j[:, s] - rig.bones["uarm.L"].head, axis=-1).max() < 0.1


def _rigid(rig: Rig, g: np.ndarray, world: np.ndarray) -> Rig:
    data = rig.to_dict()
    for b in data["bones"]:
        m = g @ np.array(b["matrix"])
        b["matrix"] = m.tolist()
        b["head"] = (g[:3, :3] @ np.array(b["head"]) + g[:3, 3]).tolist()
        b["tail"] = (g[:3, :3] @ np.array(b["tail"]) + g[:3, 3]).tolist()
    data["world_matrix"] = world.tolist()
    return Rig.from_dict(data)


@pytest.mark.parametrize("axis, angle", [((0, 0, 1.0), np.pi), ((1.0, 0, 0), -np.pi / 2)])
def test_rotations_do_not_depend_on_facing_object_scale_or_rotation(phoenix, axis, angle):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 30)
    ref = retarget(seq, rig, bone_map)
    # The same rig facing +Y (or lying Y-up) in armature space, inside an object scaled 0.01
    # and turned back (an FBX/glTF-style import): the local rotations must not change.
    g = np.eye(4)
    g[:3, :3] = axis_angle_matrix(np.array(axis), angle)
    world = np.eye(4)
    world[:3, :3] = 0.01 * axis_angle_matrix(np.array(axis), -angle)
    turned = _rigid(rig, g, world)
    other = retarget(seq, turned, bone_map)
    for name, q in ref.rotations.items():
        assert np.allclose(np.abs(np.sum(q * other.rotations[name], axis=1)), 1.0, atol=1e-6), name
    # the fitted joints come out in world space: same place, since the object turns it back
    assert np.allclose(other.fitted_joints, ref.fitted_joints * 0.01, atol=1e-6)


def test_masked_hand_is_interpolated_not_wild(phoenix):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 40)
    conf = seq.confidence.copy()
    conf[10:20, 29:50] = 0.0              # right hand lost for 10 frames
    joints = seq.joints.copy()
    joints[10:20, 29:50] = 0.0             # placeholders must not be trusted
    masked = seq.copy(joints=joints, confidence=conf)
    result = retarget(masked, rig, bone_map)
    jump = np.degrees(rotation_angle(quaternion_pairs(result.rotations["hand.R"])))
    clean = np.degrees(rotation_angle(quaternion_pairs(retarget(seq, rig, bone_map).rotations["hand.R"])))
    assert jump[9:20].max() <= max(30.0, clean.max()), jump[9:20]
    assert any("masked" in line for line in result.report)
    filled, seen = fill_masked(joints, conf > 0)
    assert seen.all()
    assert np.isclose(filled[15, 29, 0], np.interp(15, [9, 20], [joints[9, 29, 0], joints[20, 29, 0]]))


def test_fill_masked_is_np_interp_per_coordinate():
    """The batched fill does np.interp's arithmetic: bit-equal to it per joint and coordinate
    (random masks, gaps at the ends, joints never / always seen)."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        frames = int(rng.integers(1, 50))
        joints = rng.normal(size=(frames, 50, 3)) * 10
        mask = rng.random((frames, 50)) < rng.random()
        filled, seen = fill_masked(joints, mask)
        t = np.arange(frames)
        want = joints.copy()
        for j in np.flatnonzero(mask.any(0) & ~mask.all(0)):
            for c in range(3):
                want[:, j, c] = np.interp(t, t[mask[:, j]], joints[mask[:, j], j, c])
        assert np.array_equal(filled, want)
        assert np.array_equal(seen, mask.any(0))


def test_body_only_and_hand_only_maps(phoenix):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 20)
    body = {r: b for r, b in bone_map.items() if not any(f"_{f}_" in r for f in FINGERS)}
    result = retarget(seq, rig, body)
    assert "thumb1.L" not in result.rotations and "hand.L" in result.rotations
    hand = {r: b for r, b in bone_map.items() if r.startswith("right_") and (r == "right_hand" or any(f"_{f}_" in r for f in FINGERS))}
    only = retarget(seq, rig, hand)
    assert set(only.rotations) == set(hand.values())


def test_reach_mode_places_the_wrist_like_the_signer(phoenix):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 30)
    result = retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="reach", clavicles=False))
    j = result.fitted_joints
    s, e, w = ARM_JOINTS["right"]
    scale = np.linalg.norm(rig.bones["uarm.L"].head - rig.bones["uarm.R"].head)
    want = j[:, s] + canonical_to_blender(seq.joints[:, w] - seq.joints[:, s]) * scale
    reach = 0.53
    dist = np.linalg.norm(want - j[:, s], axis=-1)
    ok = (dist < reach * 0.98) & (dist > reach * 0.31)   # inside the reachable shell
    assert ok.any()
    assert np.linalg.norm(j[ok, w] - want[ok], axis=-1).max() < 1e-3


def test_two_bone_ik_reaches_and_keeps_the_pole_side():
    rng = np.random.default_rng(0)
    root = np.zeros((50, 3))
    target = rng.normal(size=(50, 3)) * 0.3
    pole = rng.normal(size=(50, 3))
    elbow, wrist = two_bone_ik(root, target, pole, 0.3, 0.25)
    assert np.allclose(np.linalg.norm(elbow - root, axis=1), 0.3, atol=1e-6)
    assert np.allclose(np.linalg.norm(wrist - elbow, axis=1), 0.25, atol=1e-6)
    reachable = np.linalg.norm(target, axis=1) < 0.549
    assert np.allclose(wrist[reachable], target[reachable], atol=1e-6)
    axis = target / np.linalg.norm(target, axis=1, keepdims=True)
    side = np.sum(np.cross(axis, elbow) * np.cross(axis, pole), axis=1)
    assert (side >= -1e-9).all(), "the elbow must stay on the pole's side"


def test_joint_limits_clamp(phoenix):
    rig, bone_map = synthetic_rig()
    rig.bones["farm.L"].rotation_limits = {"x": (-0.1, 0.1), "y": (-0.1, 0.1), "z": (-0.1, 0.1)}
    result = retarget(phoenix[0].slice_frames(0, 30), rig, bone_map,
                      options=RetargetOptions(joint_limits=True))
    euler = matrix_to_euler_xyz(quaternion_to_matrix(result.rotations["farm.L"]))
    assert np.abs(euler).max() <= 0.1 + 1e-6
    free = retarget(phoenix[0].slice_frames(0, 30), rig, bone_map)
    assert np.abs(matrix_to_euler_xyz(quaternion_to_matrix(free.rotations["farm.L"]))).max() > 0.2
    assert any("clamped" in line for line in result.report)


def test_contacts_bring_hands_together(phoenix):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 30)
    joints = seq.joints.copy()
    lw, rw = ARM_JOINTS["left"][2], ARM_JOINTS["right"][2]
    # make the signer clap: wrists (and the hands' roots) 0.05 apart in front of the chest
    for t in range(30):
        mid = (joints[t, lw] + joints[t, rw]) / 2
        for wrist, root, dx in ((lw, 8, 0.025), (rw, 29, -0.025)):
            joints[t, root:root + 21] += mid + [dx, 0, 0] - joints[t, root]
            joints[t, wrist] = joints[t, root]
    clap = seq.copy(joints=joints)
    plain = retarget(clap, rig, bone_map, options=RetargetOptions(arm_mode="direction"))
    kept = retarget(clap, rig, bone_map, options=RetargetOptions(arm_mode="direction",
                                                                 keep_contacts=True))
    placed = retarget(clap, rig, bone_map)      # the default place mode keeps it by itself
    gap = lambda r: np.linalg.norm(r.fitted_joints[:, lw] - r.fitted_joints[:, rw], axis=-1)
    scale = np.linalg.norm(rig.bones["uarm.L"].head - rig.bones["uarm.R"].head)
    assert np.median(gap(kept)) < 0.06 * scale + 1e-3
    assert np.median(gap(kept)) < np.median(gap(plain))
    assert np.median(gap(placed)) < 0.06 * scale + 1e-3


def test_bad_bone_map_is_refused(phoenix):
    rig, bone_map = synthetic_rig()
    with pytest.raises(RigError, match="no bones"):
        retarget(phoenix[0], rig, {"left_hand": "nope"})
    with pytest.raises(RigError, match="unknown roles"):
        retarget(phoenix[0], rig, {"left_paw": "hand.L"})
    with pytest.raises(RigError, match="two roles"):
        retarget(phoenix[0], rig, {"left_hand": "hand.L", "right_hand": "hand.L"})


def _finger_variant(rig: Rig, bone_map: dict[str, str], bones_per_finger: int,
                    metacarpals: bool) -> tuple[Rig, dict[str, str]]:
    """The synthetic rig with 2-bone fingers (the last bone reaching the tip) or with
    metacarpal bones between the hand and the fingers."""
    data = rig.to_dict()
    by_name = {b["name"]: b for b in data["bones"]}
    new_map = {r: b for r, b in bone_map.items() if not any(f"_{f}_" in r for f in FINGERS)}
    for side in ("L", "R"):
        role_side = "left" if side == "L" else "right"
        for finger in FINGERS:
            names = [f"{finger}{j}.{side}" for j in (1, 2, 3)]
            if bones_per_finger == 2:
                by_name[names[1]]["tail"] = by_name[names[2]]["tail"]
                by_name[names[1]]["matrix"] = None
                data["bones"] = [b for b in data["bones"] if b["name"] != names[2]]
                names = names[:2]
            for j, n in enumerate(names, start=1):
                new_map[f"{role_side}_{finger}_{j}"] = n
            if metacarpals and finger != "thumb":
                hand = by_name[f"hand.{side}"]
                meta = f"meta_{finger}.{side}"
                data["bones"].append({"name": meta, "parent": hand["name"], "head": hand["head"],
                                      "tail": by_name[names[0]]["head"]})
                by_name[names[0]]["parent"] = meta
                new_map[f"{role_side}_{finger}_0"] = meta
    for b in data["bones"]:
        if b.get("matrix") is None:
            b.pop("matrix", None)
    return Rig.from_dict(data), new_map


@pytest.mark.parametrize("bones, metacarpals", [(2, False), (3, True)])
def test_shorter_fingers_and_metacarpals(phoenix, bones, metacarpals):
    rig, bone_map = _finger_variant(*synthetic_rig(), bones, metacarpals)
    seq = phoenix[0].slice_frames(0, 30)
    result = retarget(seq, rig, bone_map)
    posed = rig.pose(result.basis_matrices(), frames=seq.num_frames)
    src = canonical_to_blender(seq.joints)
    root = HAND_START["left"]
    for finger in FINGERS:
        pts = [root] + [root + k for k in FINGER_CHAINS[finger]]
        checks = [(1, pts[1], pts[2])]
        if bones == 2:
            checks.append((2, pts[2], pts[4]))      # the second bone points at the tip
        if metacarpals and finger != "thumb":
            checks.append((0, pts[0], pts[1]))
        for k, a, b in checks:
            bone = bone_map[f"left_{finger}_{k}"]
            nxt = bone_map.get(f"left_{finger}_{k + 1}")
            end_rest = rig.effective_end(bone, nxt)
            end = (posed[bone] @ (np.linalg.inv(rig.bones[bone].matrix) @ np.append(end_rest, 1)))[:, :3]
            got = end - posed[bone][:, :3, 3]
            want = src[:, b] - src[:, a]
            cos = np.sum(got * want, -1) / np.linalg.norm(got, axis=-1) / np.linalg.norm(want, axis=-1)
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5, (finger, k)


def _palm_turns(result) -> np.ndarray:
    """Degrees the rig's posed palms (from the fitted joints) turn between frames."""
    from signgen.core.kinematics import palm_frame
    from signgen.rigs.ik import frame
    out = []
    for side in ("left", "right"):
        along, radial, _ = palm_frame(result.fitted_joints, side)
        f = frame(along, radial)
        out.append(np.degrees(rotation_angle(np.swapaxes(f[:-1], -1, -2) @ f[1:])))
    return np.concatenate(out)


def test_hand_flip_gate_removes_impossible_turns(phoenix):
    """PHOENIX's lifted 3-D hands flip now and then (palm turned > 90 deg in one frame);
    the optional gate re-fills such frames from their good neighbours."""
    rig, bone_map = synthetic_rig()
    # direction mode: there the arms do not depend on the hand (place mode puts the wrist at
    # the hand's root, which the gate re-fills)
    plain = [retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="direction"))
             for seq in phoenix]
    gated = [retarget(seq, rig, bone_map, options=RetargetOptions(max_hand_turn_deg=60.0,
                                                                  arm_mode="direction"))
             for seq in phoenix]
    before = np.concatenate([_palm_turns(r) for r in plain])
    after = np.concatenate([_palm_turns(r) for r in gated])
    assert (before > 90).sum() >= 3, "these sequences have flips to remove"
    assert (after > 90).sum() <= (before > 90).sum() // 2
    assert any("re-filled" in line for r in gated for line in r.report)
    # the arms are not touched by the gate
    assert np.allclose(np.abs(np.sum(plain[0].rotations["uarm.R"] * gated[0].rotations["uarm.R"], 1)), 1, atol=1e-6)


def test_hand_never_seen_follows_the_forearm(phoenix):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 20)
    conf = seq.confidence.copy()
    conf[:, 9:29] = 0.0                      # left hand points (not the wrist) never seen
    result = retarget(seq.copy(confidence=conf), rig, bone_map)
    assert any("never seen" in line for line in result.report)
    q = result.rotations["hand.L"]
    assert np.allclose(np.abs(q[:, 0]), 1.0, atol=1e-6), "the hand stays straight on the forearm"
    assert "index1.L" not in result.rotations and "index1.R" in result.rotations


def test_wrist_bend_guidance(phoenix):
    """With max_wrist_bend_deg the posed palm never bends further from the forearm than the
    limit (PHOENIX's lifted hands reach 120+ deg); without it the data is copied."""
    from signgen.core.kinematics import palm_frame
    rig, bone_map = synthetic_rig()
    seq = phoenix[1]

    def bends(result):
        j = result.fitted_joints
        out = []
        for side in ("left", "right"):
            s, e, w = ARM_JOINTS[side]
            along, _, _ = palm_frame(j, side)
            f = (j[:, w] - j[:, e]) / np.linalg.norm(j[:, w] - j[:, e], axis=-1, keepdims=True)
            out.append(np.degrees(np.arccos(np.clip(np.sum(along * f, -1), -1, 1))))
        return np.concatenate(out)

    free = retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="direction"))
    limited = retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="direction",
                                                                   max_wrist_bend_deg=80.0))
    # The rig's own palm sits a little off its forearm axis at rest: allow that offset.
    rest_offset = np.degrees(np.arccos(np.clip(np.dot(
        rig.effective_direction("farm.R", "hand.R"),
        (rig.bones["middle1.R"].head - rig.bones["hand.R"].head)
        / np.linalg.norm(rig.bones["middle1.R"].head - rig.bones["hand.R"].head)), -1, 1)))
    assert bends(free).max() > 100
    assert bends(limited).max() <= 80 + rest_offset + 1.0
    assert any("wrist bend limited" in line for line in limited.report)


def test_hand_only_rig_keeps_the_signer_on_its_wrist(phoenix):
    rig, bone_map = synthetic_rig()
    seq = phoenix[0].slice_frames(0, 10)
    hand = {r: b for r, b in bone_map.items()
            if r == "right_hand" or (r.startswith("right_") and r.count("_") == 2)}
    result = retarget(seq, rig, hand)
    j = result.fitted_joints
    root = HAND_START["right"]
    assert np.allclose(j[:, root], rig.bones["hand.R"].head, atol=1e-9)
    # the body keypoints keep the signer's shape around that wrist
    rel = np.linalg.norm(j[:, 1] - j[:, root], axis=-1)
    data = np.linalg.norm(seq.joints[:, 1] - seq.joints[:, root], axis=-1)
    assert np.allclose(rel / data, rel[0] / data[0], rtol=1e-4)


def test_torso_turns_with_the_shoulders(phoenix):
    rig, bone_map = synthetic_rig()
    bone_map = dict(bone_map, chest="chest")
    seq = phoenix[1]
    plain = retarget(seq, rig, bone_map)
    turned = retarget(seq, rig, bone_map, options=RetargetOptions(torso=True, arm_mode="direction"))
    assert "chest" not in plain.rotations and "chest" in turned.rotations
    angle = np.degrees(rotation_angle(quaternion_to_matrix(turned.rotations["chest"])))
    assert 0.5 < angle.max() <= 20.0 + 1e-6
    # arm directions stay exact with the chest turned
    err = direction_errors(rig, bone_map, seq, turned)
    assert np.percentile(err, 95) < 2.0


def test_quaternion_signs_are_made_continuous():
    from signgen.rigs.ik import continuous_quaternions, matrix_to_quaternion
    rng = np.random.default_rng(3)
    t = np.linspace(0, 6, 300)     # a turn of more than 180 deg about one axis
    q = np.stack([np.cos(t / 2), np.sin(t / 2), 0 * t, 0 * t], axis=1)
    flipped = q * np.where(rng.random(300) < 0.4, -1.0, 1.0)[:, None]
    c = continuous_quaternions(flipped)
    assert (np.sum(c[1:] * c[:-1], axis=1) > 0).all() and c[0, 0] >= 0
    assert np.allclose(c, q)
    # and matrices -> quaternions -> matrices round-trips for all four Shepperd branches
    m = quaternion_to_matrix(rng.normal(size=(200, 4)))
    assert np.allclose(quaternion_to_matrix(matrix_to_quaternion(m)), m, atol=1e-9)


def test_collapsed_keypoints_never_become_singular_rotations(shared_data):
    """2-D footage puts finger points on top of each other: a zero-length bone has no
    direction; the solver treats the point as missing and every rotation stays finite."""
    import warnings

    from signgen.rigs.solver import _collapsed_joints
    clips = sorted((shared_data / "how2sign_openpose" / "clips" / "dev" / "json").iterdir())
    seq = load_keypoints(clips[0])[0]
    assert _collapsed_joints(seq.joints).any()  # this clip really has coincident keypoints
    rig, bone_map = synthetic_rig()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        result = retarget(seq, rig, bone_map)
    assert result.rotations and all(np.isfinite(q).all() for q in result.rotations.values())
    assert any("masked keypoints interpolated" in line for line in result.report)


def test_forearm_twist_does_not_flip_where_the_forearm_passes_the_palms_radial_axis():
    """The forearm's roll follows the palm's radial axis; where the forearm comes near that
    axis (a wrist deviated ~90 deg) its part across the forearm vanishes and the roll flips
    (136-168 deg between two frames of a generated take). twist_reference carries the radial
    axis onto the forearm by the smallest turn from the palm's along axis, so a forearm
    sweeping through the radial axis rolls smoothly, and for a wrist only flexed it is the
    radial axis itself (the old reference)."""
    from signgen.rigs.ik import frame
    from signgen.rigs.solver import twist_reference
    T = 61
    along, radial = np.tile([1.0, 0.0, 0.0], (T, 1)), np.tile([0.0, 1.0, 0.0], (T, 1))
    # the forearm swings from along the hand, over the radial axis (t = 30), out past it
    a = np.radians(np.linspace(-10.0, 170.0, T))
    forearm = np.stack([np.cos(a), np.sin(a), np.full(T, 0.02)], -1)
    forearm /= np.linalg.norm(forearm, axis=-1, keepdims=True)

    def max_roll_step(reference):
        f = frame(forearm, reference)
        rel = np.swapaxes(f[:-1], -1, -2) @ f[1:]
        return np.degrees(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1))).max()

    assert max_roll_step(radial) > 90.0                                 # the old reference flips
    ref = twist_reference(forearm, along, radial)
    assert max_roll_step(ref) < 10.0                                    # a 3 deg step sweep
    flexed = np.stack([np.cos(a), np.zeros(T), np.sin(a)], -1)          # bent towards the palm
    assert np.allclose(twist_reference(flexed, along, radial), radial, atol=1e-12)
