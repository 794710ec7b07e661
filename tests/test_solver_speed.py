"""The batched retargeter against slow, explicit references on real PHOENIX14T data.

* `reference_pose`: Blender's pose formula written out per frame and per bone with
  `np.linalg.inv` (and scipy for COPY_ROTATION slerps), independent of `PoseEvaluator`.
* The one-bone-at-a-time solving order (what the solver did before it batched fingers, sides
  and clavicles) must give the same result as the batched order.
* Exact invariants: every arm and finger bone points along its keypoint segment and every
  hand's palm frame is the data's, checked through the reference FK.
* The hot path uses no LAPACK call (batched `np.linalg.inv` was most of its time).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from signgen.core import roles
from signgen.core.io import load_keypoints
from signgen.core.kinematics import palm_frame
from signgen.core.skeleton import canonical_to_blender
from signgen.rigs import solver as solver_mod
from signgen.rigs.ik import quaternion_to_matrix, rotation_angle
from signgen.rigs.rig_model import Rig, affine_inverse, inverse3, nearest_rotations, orthonormalise
from signgen.rigs.solver import RetargetOptions, quaternion_pairs, retarget

from file_modules import load_module

# The synthetic A-pose rig of test_solver.py (tests are not a package: load it by path).
_solver_tests = load_module(Path(__file__).with_name("test_solver.py"), "_solver_tests")
FINGERS, synthetic_rig = _solver_tests.FINGERS, _solver_tests.synthetic_rig


@pytest.fixture(scope="module")
def phoenix(shared_data):
    return load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[:3]


def constrained_rig() -> tuple[Rig, dict[str, str]]:
    """The synthetic rig with Rigify-like constraint wiring: fingers hang from a DEF hand
    that COPY_TRANSFORMS the mapped hand (its first source is missing), the neck half-follows
    the hips (COPY_ROTATION 0.5), the head does not inherit rotation."""
    rig, bone_map = synthetic_rig()
    data = rig.to_dict()
    by_name = {b["name"]: b for b in data["bones"]}
    for s in ("L", "R"):
        hand = by_name[f"hand.{s}"]
        data["bones"].append({**hand, "name": f"DEF-hand.{s}", "parent": None,
                              "copy_sources": [f"missing.{s}", f"hand.{s}"]})
        for finger in FINGERS:
            by_name[f"{finger}1.{s}"]["parent"] = f"DEF-hand.{s}"
    by_name["neck"]["copy_rotations"] = [["hips", 0.5]]
    by_name["head"]["inherit_rotation"] = False
    return Rig.from_dict(data), bone_map


def basis_of(result, frames: int) -> dict[str, np.ndarray]:
    out = {}
    for name, q in result.rotations.items():
        m = np.tile(np.eye(4), (frames, 1, 1))
        m[:, :3, :3] = quaternion_to_matrix(q)
        if name in result.locations:
            m[:, :3, 3] = result.locations[name]
        out[name] = m
    return out


def reference_pose(rig: Rig, basis: dict[str, np.ndarray], t: int, names) -> dict[str, np.ndarray]:
    """(4, 4) posed armature-space matrices of `names` at frame t, one bone at a time."""
    memo: dict[str, np.ndarray] = {}

    def leads(n: str, depth: int = 0) -> bool:
        bone = rig.bones[n]
        if n in basis:
            return True
        if depth > 256:
            return False
        if any(s in rig.bones and leads(s, depth + 1) for s in bone.copy_sources):
            return True
        return bone.parent is not None and leads(bone.parent, depth + 1)

    def posed(n: str) -> np.ndarray:
        if n in memo:
            return memo[n]
        bone = rig.bones[n]
        source = None if n in basis else next(
            (s for s in bone.copy_sources if s in rig.bones and s != n and leads(s)), None)
        if source is not None:
            memo[n] = posed(source)
            return memo[n]
        if bone.parent is None:
            local = bone.matrix.copy()
        else:
            parent = rig.bones[bone.parent]
            rel = np.linalg.inv(parent.matrix) @ bone.matrix
            local = posed(bone.parent) @ rel
            if not bone.inherit_rotation:
                local[:3, :3] = (parent.matrix @ rel)[:3, :3]
        for s, w in bone.copy_rotations:
            if s not in rig.bones or s == n or w <= 0:
                continue
            src = posed(s)[:3, :3]
            src = src / np.linalg.norm(src, axis=0)
            scale = np.linalg.norm(local[:3, :3], axis=0)
            cur = local[:3, :3] / scale
            if w < 0.999:
                turn = Rotation.from_matrix(cur.T @ src).as_rotvec() * w
                src = cur @ Rotation.from_rotvec(turn).as_matrix()
            local[:3, :3] = src * scale
        memo[n] = local @ basis[n][t] if n in basis else local
        return memo[n]

    return {n: posed(n) for n in names}


def assert_fk_matches_reference(rig: Rig, result, frames: int, step: int) -> None:
    basis = basis_of(result, frames)
    names = list(result.bone_map.values())
    fast = rig.pose(basis, names=names, frames=frames)
    worst = 0.0
    for t in range(0, frames, step):
        ref = reference_pose(rig, basis, t, names)
        worst = max(worst, max(float(np.abs(fast[n][t] - ref[n]).max()) for n in names))
    scale = max(float(np.abs(rig.bones[n].head).max()) for n in names) + 1.0
    assert worst < 1e-9 * scale, worst


def same_results(a, b, tol: float = 1e-10) -> None:
    assert set(a.rotations) == set(b.rotations) and set(a.locations) == set(b.locations)
    for name in a.rotations:
        assert np.abs(a.rotations[name] - b.rotations[name]).max() <= tol, name
    for name in a.locations:
        assert np.abs(a.locations[name] - b.locations[name]).max() <= tol, name
    assert np.abs(a.fitted_joints - b.fitted_joints).max() <= tol
    assert sorted(a.report) == sorted(b.report)


def one_at_a_time(monkeypatch) -> None:
    """Make the solver treat every batch as coupled: one bone per step, in the old order."""
    monkeypatch.setattr(solver_mod._Solver, "_coupled", lambda self, owner, down=False: True)


OPTIONS = [RetargetOptions(),
           RetargetOptions(arm_mode="reach", keep_contacts=True, torso=True),
           RetargetOptions(joint_limits=True, max_hand_turn_deg=60, max_wrist_bend_deg=80)]


@pytest.mark.parametrize("make_rig", [synthetic_rig, constrained_rig])
def test_pose_matches_the_per_frame_reference(phoenix, make_rig):
    rig, bone_map = make_rig()
    for seq in phoenix:
        result = retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="direction"))
        assert_fk_matches_reference(rig, result, seq.num_frames, step=7)


@pytest.mark.parametrize("make_rig", [synthetic_rig, constrained_rig])
def test_batched_solving_equals_one_bone_at_a_time(phoenix, make_rig, monkeypatch):
    rig, bone_map = make_rig()
    batched = [retarget(seq, rig, bone_map, options=o) for seq in phoenix for o in OPTIONS]
    one_at_a_time(monkeypatch)
    single = [retarget(seq, rig, bone_map, options=o) for seq in phoenix for o in OPTIONS]
    for a, b in zip(batched, single):
        same_results(a, b)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.mark.parametrize("make_rig", [synthetic_rig, constrained_rig])
def test_directions_and_palms_are_exact_through_the_reference(phoenix, make_rig):
    """The synthetic rig faces -Y with Z up, so armature space is Blender's canonical frame."""
    rig, bone_map = make_rig()
    seq = phoenix[1]
    result = retarget(seq, rig, bone_map, options=RetargetOptions(arm_mode="direction"))
    basis = basis_of(result, seq.num_frames)
    src = canonical_to_blender(seq.joints)
    names = list(bone_map.values())
    frames = range(0, seq.num_frames, 5)
    poses = [reference_pose(rig, basis, t, names) for t in frames]
    worst_dir = 0.0
    for role, nxt, a, b in roles.measured_segments(bone_map):
        bone = bone_map[role]
        end = rig.effective_end(bone, bone_map.get(nxt) if nxt else None)
        local_end = np.linalg.inv(rig.bones[bone].matrix) @ np.append(end, 1.0)
        got = np.array([(p[bone] @ local_end)[:3] - p[bone][:3, 3] for p in poses])
        worst_dir = max(worst_dir, float(_angle_deg(got, src[list(frames), b] - src[list(frames), a]).max()))
    assert worst_dir < 1e-4, worst_dir
    for side, s in (("left", "L"), ("right", "R")):
        along, radial, _ = palm_frame(seq.joints[list(frames)], side)
        want_along, want_radial = canonical_to_blender(along), canonical_to_blender(radial)
        hand = rig.bones[f"hand.{s}"]
        a0 = rig.bones[f"middle1.{s}"].head - hand.head
        r0 = rig.bones[f"index1.{s}"].head - rig.bones[f"pinky1.{s}"].head
        rot = np.array([p[f"hand.{s}"][:3, :3] @ orthonormalise(hand.matrix[:3, :3]).T for p in poses])
        got_along = rot @ a0
        got_radial = rot @ (r0 - np.dot(r0, a0) / np.dot(a0, a0) * a0)
        assert _angle_deg(got_along, want_along).max() < 1e-4
        assert _angle_deg(got_radial, want_radial).max() < 1e-4


def test_the_hot_path_calls_no_lapack(phoenix, monkeypatch):
    rig, bone_map = constrained_rig()
    expected = retarget(phoenix[1], rig, bone_map, options=OPTIONS[1])

    def refuse(*args, **kwargs):
        raise AssertionError("LAPACK call in the retarget hot path")

    for name in ("inv", "det", "solve", "svd", "eig", "qr"):
        monkeypatch.setattr(np.linalg, name, refuse)
    for options in OPTIONS:
        retarget(phoenix[1], rig, bone_map, options=options)
    same_results(retarget(phoenix[1], rig, bone_map, options=OPTIONS[1]), expected, tol=0.0)


def test_closed_form_inverses_and_rotations():
    rng = np.random.default_rng(3)
    rot = Rotation.random(200, random_state=4).as_matrix()
    noisy = rot + rng.normal(scale=1e-5, size=rot.shape)     # float32-like rest noise
    assert np.abs(inverse3(noisy) - np.linalg.inv(noisy)).max() < 1e-12
    m = np.tile(np.eye(4), (200, 1, 1))
    m[:, :3, :3] = noisy
    m[:, :3, 3] = rng.normal(size=(200, 3))
    assert np.abs(affine_inverse(m) - np.linalg.inv(m)).max() < 1e-12
    near = nearest_rotations(noisy)
    assert np.abs(near - np.array([orthonormalise(x) for x in noisy])).max() < 1e-12
    reflected = noisy.copy()
    reflected[0, :, 0] *= -1                                  # falls back to the SVD
    assert np.abs(nearest_rotations(reflected)[0] - orthonormalise(reflected[0])).max() < 1e-12


def _load_armature(path: Path):
    pytest.importorskip("bpy")
    from signgen.app.blender.rig_files import load_rig_scene
    return load_rig_scene(str(path))


@pytest.mark.parametrize("rig_file", ["mpfb_game_engine.glb", "mpfb_rigify.blend"])
def test_real_rigs_match_the_references(phoenix, shared_rigs, rig_file, monkeypatch):
    """Real rig structures (the Rigify file has COPY_TRANSFORMS chains and COPY_ROTATION)."""
    bpy = pytest.importorskip("bpy")
    from signgen.app.blender.blender_rig import rig_from_armature
    from signgen.rigs.presets import detect_preset
    try:
        rig = rig_from_armature(_load_armature(shared_rigs / rig_file))
        bone_map = detect_preset(rig).mapped
        seq = phoenix[1]
        batched = [retarget(seq, rig, bone_map, options=o) for o in OPTIONS]
        assert_fk_matches_reference(rig, batched[0], seq.num_frames, step=10)
        with monkeypatch.context() as patch:
            one_at_a_time(patch)
            single = [retarget(seq, rig, bone_map, options=o) for o in OPTIONS]
        for a, b in zip(batched, single):
            same_results(a, b)
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)


def test_palm_roll_smoothing_calms_the_forearm_and_keeps_directions(shared_data):
    """PHOENIX's lifted 3-D hands flip their radial axis; smoothing the palm roll (off by
    default) must cut the forearm's > 45 deg/frame jumps while every bone direction and the
    palm's pointing stay exactly the data's."""
    seqs = load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[:12]
    rig, bone_map = synthetic_rig()
    smooth = RetargetOptions(palm_roll_smoothing=2.0, arm_mode="direction")
    jumps = {None: [], 2.0: []}
    for seq in seqs:
        for sigma, options in ((None, RetargetOptions(arm_mode="direction")), (2.0, smooth)):
            result = retarget(seq, rig, bone_map, options=options)
            jumps[sigma].append(np.degrees(rotation_angle(quaternion_pairs(result.rotations["farm.R"]))))
        err = _solver_tests.direction_errors(rig, bone_map, seq, result)
        assert err.max() < 1e-4, err.max()
        basis = basis_of(result, seq.num_frames)
        hand = rig.bones["hand.R"]
        posed = rig.pose(basis, names=["hand.R"], frames=seq.num_frames)["hand.R"]
        a0 = rig.bones["middle1.R"].head - hand.head
        got = posed[:, :3, :3] @ orthonormalise(hand.matrix[:3, :3]).T @ a0
        want = canonical_to_blender(palm_frame(seq.joints, "right")[0])
        assert _angle_deg(got, want).max() < 1e-4
    before, after = (float((np.concatenate(jumps[k]) > 45).mean()) for k in (None, 2.0))
    print(f"forearm > 45 deg/frame: {before:.3f} -> {after:.3f}")
    assert before > 0.08 and after < 0.6 * before, (before, after)
    with pytest.raises(ValueError, match="palm_roll_smoothing"):
        RetargetOptions(palm_roll_smoothing=0)
