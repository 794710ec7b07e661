"""bpy tests: reading real rigs, the FK model against Blender's own evaluation, detection
on every rig in ../shared/rigs and Blender's generated Rigify human, and measured accuracy."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core.io import load_keypoints  # noqa: E402
from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.rigs.presets import detect_preset  # noqa: E402
from signgen.rigs.rig_model import RigError, axis_angle_matrix  # noqa: E402
from signgen.rigs.solver import retarget  # noqa: E402

from file_modules import load_script

measure_mod = load_script("measure_retarget_accuracy.py", "measure_retarget_accuracy")

RIG_FILES = ["mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb", "mpfb_mixamo.glb",
             "mpfb_openpose.glb", "mpfb_rigify.blend", "webxr_generic_hand_left.glb",
             "webxr_generic_hand_right.glb"]
EXPECTED = {
    "mpfb_game_engine.glb": "Unreal (UE4/UE5 mannequin, MPFB game engine)",
    "mpfb_game_engine_tpose.glb": "Unreal (UE4/UE5 mannequin, MPFB game engine)",
    "mpfb_mixamo.glb": "Mixamo",
    "mpfb_openpose.glb": "OpenPose body",
    "mpfb_rigify.blend": "Rigify (generated rig, FK controls)",
    "webxr_generic_hand_left.glb": "WebXR hand (left)",
    "webxr_generic_hand_right.glb": "WebXR hand (right)",
    "rigify": "Rigify (generated rig, FK controls)",
    "metarig": "Rigify metarig",
}
FULL_FINGERS = {"mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb", "mpfb_mixamo.glb",
                "mpfb_rigify.blend", "rigify", "webxr_generic_hand_left.glb",
                "webxr_generic_hand_right.glb"}


def load(spec: str, shared_rigs: Path):
    if spec == "metarig":
        bpy.ops.wm.read_factory_settings(use_empty=True)
        import addon_utils
        addon_utils.enable("rigify", default_set=True)
        bpy.ops.object.armature_human_metarig_add()
        return bpy.context.object
    return measure_mod.load_rig(spec if spec == "rigify" else str(shared_rigs / spec))


@pytest.fixture(scope="module")
def sequences(shared_data):
    phoenix = load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[:1]
    dgs = sorted((shared_data / "dgs_corpus_sample" / "test").glob("*.pose"))[:1]
    return phoenix + load_keypoints(dgs[0])


@pytest.fixture(autouse=True, scope="module")
def _clean():
    yield
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.parametrize("spec", RIG_FILES + ["rigify", "metarig"])
def test_detects_the_right_preset(spec, shared_rigs):
    rig = rig_from_armature(load(spec, shared_rigs))
    det = detect_preset(rig)
    assert det.preset is not None and det.preset.name == EXPECTED[spec], det.message
    assert det.score >= 0.8, det.message
    if spec == "mpfb_openpose.glb":
        assert "body only" in det.message
    if spec.startswith("webxr"):
        assert "hands only" in det.message and len(det.mapped) == 25


def test_rigify_deform_bones_are_not_chosen_over_controls(shared_rigs):
    det = detect_preset(rig_from_armature(load("mpfb_rigify.blend", shared_rigs)))
    ranking = dict(det.ranking)
    assert ranking["Rigify (generated rig, FK controls)"] > ranking["Rigify deform bones (DEF-)"]
    assert det.mapped["left_upper_arm"] == "upper_arm_fk.L"


def test_reader_refuses_non_armatures():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(RigError, match="not an armature"):
        rig_from_armature(bpy.context.object)


@pytest.mark.parametrize("spec", ["mpfb_game_engine.glb", "rigify"])
def test_fk_model_matches_blender(spec, shared_rigs):
    """Random rotations on the mapped bones: the pure FK model and Blender agree, Rigify's
    constraint chains (DEF- bones copying the FK controls) included."""
    obj = load(spec, shared_rigs)
    rig = rig_from_armature(obj)
    det = detect_preset(rig)
    for bone, props in det.preset.set_properties.items():
        for k, v in props.items():
            obj.pose.bones[bone][k] = v
    rng = np.random.default_rng(1)
    basis = {}
    for role, name in det.mapped.items():
        if role in ("hips", "spine", "chest"):
            continue   # torso controls drive Rigify's spine through partial constraints
        axis = rng.normal(size=3)
        m = np.eye(4)
        m[:3, :3] = axis_angle_matrix(axis / np.linalg.norm(axis), rng.uniform(0.1, 0.6))
        basis[name] = m[None]
        pb = obj.pose.bones[name]
        pb.rotation_mode = "QUATERNION"
        from signgen.rigs.ik import matrix_to_quaternion
        pb.rotation_quaternion = matrix_to_quaternion(m[:3, :3])
    bpy.context.view_layer.update()
    check = list(basis)
    check += [n for n in ("DEF-hand.L", "DEF-f_index.02.L", "DEF-forearm.L") if n in rig.bones]
    posed = rig.pose(basis, names=check, frames=1)
    for name in check:
        blender = np.array(obj.pose.bones[name].matrix)
        assert np.allclose(posed[name][0][:3, 3], blender[:3, 3], atol=1e-4), name
        assert np.allclose(posed[name][0][:3, 1], blender[:3, 1] / np.linalg.norm(blender[:3, 1]), atol=1e-3), name


@pytest.mark.parametrize("spec", RIG_FILES + ["rigify"])
def test_measured_accuracy(spec, shared_rigs, sequences):
    """Applied in Blender and evaluated there: direction errors and wrist error (direction
    mode, where they are ~0 by construction: the solver and Blender agree)."""
    from signgen.rigs.solver import RetargetOptions
    for seq in sequences:
        obj = load(spec, shared_rigs)
        r = measure_mod.measure(obj, seq, frames=24, options=RetargetOptions(arm_mode="direction"))
        directions = [r[k] for k in ("arm_median_deg", "finger_median_deg") if k in r]
        assert directions, r
        assert r["median_deg"] <= 5.0 and r["p95_deg"] <= 15.0, r
        # neck, head and clavicles too: Blender shows what the solver meant
        assert r["fk_model_max_deg"] < 0.5, r
        if spec in FULL_FINGERS:
            assert r["finger_n"] > 0 and r["finger_p95_deg"] <= 15.0, r
            assert r["palm_median_deg"] <= 5.0 and r["palm_p95_deg"] <= 15.0, r
        if "wrist_median_rel" in r:
            assert r["wrist_p95_rel"] <= 0.05, r
        if spec in ("rigify", "mpfb_rigify.blend"):
            # the deform bones (what moves the mesh) follow the keyed FK controls
            assert r["deform_check"]["median_deg"] < 1.0, r["deform_check"]


@pytest.mark.parametrize("spec", ["mpfb_game_engine.glb", "mpfb_mixamo.glb", "rigify"])
def test_sign_fidelity_in_blender(spec, shared_rigs, sequences):
    """Default place mode, measured by rigs.fidelity on the depsgraph-evaluated rig against
    targets from the keypoints and the rig's measured proportions (its mesh nose).
    Measured over 11 sequences of up to 200 frames (docs/retargeting.md, round 3): wrist
    median <= 0.030 sw, p95 <= 0.099 (the face / sternum distances move wrists by <= 0.05),
    hand shape and thumb ~0 deg, palm median ~0 (p95 <= 15.9: hands turned onto the wrist
    limit); the tolerances are the issue's targets."""
    for seq in sequences:
        obj = load(spec, shared_rigs)
        r = measure_mod.measure(obj, seq, frames=24)
        assert r["fid_wrist_err_sw_median"] <= 0.05 and r["fid_wrist_err_sw_p95"] <= 0.12, r
        assert r["fid_handshape_deg_median"] <= 3.0 and r["fid_handshape_deg_p95"] <= 10.0, r
        assert r["fid_thumb_deg_median"] <= 5.0 and r["fid_palm_deg_median"] <= 5.0, r
        assert r["missing_jump_max_deg"] <= 90.0, r


def test_half_untracked_capture_in_blender(shared_rigs, shared_data, tmp_path):
    """A real MediaPipe take (DGS train_12, 152 frames) with its hands untracked in about half
    of the frames (scripts/drop_hand_tracking.py: the fastest frames, both ends, random runs;
    a stand-in for a phone capture), written and read back as a .pose file, on the
    depsgraph-evaluated MPFB rig: untracked share 0.42 after core.io fills the <= 10-frame
    gaps; no missing-data jump over 90 deg (measured 50; 134 before the gap policy kept one
    way round to the rest hand per gap: a ring finger bent 155 deg backwards at a gap's edge),
    the tracked frames' wrists where the signer's are (measured 0.000 / 0.050 sw)."""
    drop = load_script("drop_hand_tracking.py", "drop_hand_tracking")
    raw = load_keypoints(shared_data / "dgs_corpus_sample" / "train" / "train_12_original.pose",
                         fill_gaps=False)[0]
    path = tmp_path / "half_untracked.pose"
    from signgen.core.io import save_keypoints
    save_keypoints(drop.drop_hands(raw, 0.5, seed=0), path)
    seq = load_keypoints(path)[0]
    obj = load("mpfb_game_engine.glb", shared_rigs)
    r = measure_mod.measure(obj, seq, frames=seq.num_frames)
    assert abs(r["fid_untracked_share"] - 0.42) < 0.01, r
    assert r["missing_jump_max_deg"] <= 90.0, r
    assert r["fid_wrist_err_sw_median"] <= 0.01 and r["fid_wrist_err_sw_p95"] <= 0.06, r
    assert r["fid_handshape_deg_p95"] <= 1.0 and r["fid_palm_deg_median"] <= 1.0, r


def test_wrist_limit_in_blender(shared_rigs, shared_data):
    """On the depsgraph-evaluated MPFB rig (rigs.fidelity's wrist_new_*: KALS wrist angles of
    the posed joints past core.kals' limit where the signer's are within it): without the
    wrist limit place mode bends the wrist past it in DGS test_11 (measured 22 angle-frames,
    worst 52 deg), with it (the default) in none; the wrist lands where it did, the palm
    median stays ~0 (p95 12.3 deg: frames whose hand turned onto the limit)."""
    from signgen.rigs.solver import RetargetOptions
    seq = load_keypoints(shared_data / "dgs_corpus_sample" / "test" / "test_11_original.pose")[0]
    got = {}
    for limit in (False, True):
        obj = load("mpfb_game_engine.glb", shared_rigs)
        got[limit] = measure_mod.measure(obj, seq, frames=200,
                                         options=RetargetOptions(wrist_limit=limit))
    off, on = got[False], got[True]
    assert off["fid_wrist_new_violations"] >= 15 and off["fid_wrist_new_excess_max_deg"] > 40, off
    assert on["fid_wrist_new_violations"] == 0 and on["fid_wrist_new_excess_max_deg"] < 1.0, on
    assert abs(on["fid_wrist_err_sw_p95"] - off["fid_wrist_err_sw_p95"]) < 1e-3
    assert on["fid_palm_deg_median"] < 0.01 and on["fid_palm_deg_p95"] < 15.0, on


def test_fidelity_sees_a_direction_mode_miss(shared_rigs, sequences):
    """Direction mode copies directions: the wrist lands off the signer's place (the
    issue measured 0.29 sw median on the MPFB rig), which the fidelity metric reports."""
    from signgen.rigs.solver import RetargetOptions
    obj = load("mpfb_game_engine.glb", shared_rigs)
    r = measure_mod.measure(obj, sequences[0], frames=24, options=RetargetOptions(arm_mode="direction"))
    assert r["fid_wrist_err_sw_median"] > 0.1, r


def test_scaled_and_turned_object(shared_rigs, sequences):
    """An armature object scaled 0.01 and turned 90 degrees: same local rotations, and the
    posed rig still matches the data in the object's own facing."""
    seq = sequences[0].slice_frames(0, 12)
    obj = load("mpfb_game_engine.glb", shared_rigs)
    ref = retarget(seq, rig_from_armature(obj), detect_preset(rig_from_armature(obj)).mapped)
    obj.rotation_euler = (0.0, 0.0, np.pi / 2)
    obj.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.update()
    rig = rig_from_armature(obj)
    assert np.isclose(abs(np.linalg.det(rig.world_matrix[:3, :3])), 1e-6)
    turned = retarget(seq, rig, detect_preset(rig).mapped)
    for name, q in ref.rotations.items():
        assert np.allclose(np.abs(np.sum(q * turned.rotations[name], axis=1)), 1, atol=1e-6)
    r = measure_mod.measure(obj, seq, frames=12)
    assert r["fid_wrist_err_sw_p95"] <= 0.12 and r["fid_palm_deg_median"] <= 5.0, r


def test_bake_module_reproduces_the_pose(shared_rigs, sequences):
    """Baked through app.blender.bake (F-curves, frame_set) the rig shows the same pose."""
    obj = load("mpfb_mixamo.glb", shared_rigs)
    r = measure_mod.measure(obj, sequences[0], frames=12, bake=True)
    assert r["finger_median_deg"] <= 5.0 and r["fid_wrist_err_sw_p95"] <= 0.12, r


def test_the_measurement_sees_a_wrong_pose(shared_rigs, sequences):
    """The accuracy check is not vacuous: leave the left index finger and right forearm at
    rest and it reports large errors (and a wrist miss) for them."""
    def tamper(result):
        for bone in ("index_01_l", "index_02_l", "lowerarm_r"):
            result.rotations[bone] = np.tile([1.0, 0, 0, 0], (result.num_frames, 1))
    obj = load("mpfb_game_engine.glb", shared_rigs)
    r = measure_mod.measure(obj, sequences[0], frames=12, tamper=tamper)
    assert r["per_bone_median_deg"]["left_index_1"] > 10
    assert r["per_bone_median_deg"]["right_forearm"] > 10
    assert r["palm_p95_deg"] > 10
    assert r["wrist_p95_rel"] > 0.05
    # and the independent fidelity metrics see it too
    assert r["fid_wrist_err_sw_median"] > 0.1 and r["fid_handshape_deg_p95"] > 20, r


def test_fk_model_inherit_rotation_off():
    """A bone with 'Inherit Rotation' off follows its parent's position, not its turn."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bpy.data.armatures.new("A")
    obj = bpy.data.objects.new("A", arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    root = arm.edit_bones.new("root")
    root.head, root.tail, root.roll = (0, 0, 0), (0, 0.3, 0.1), 0.4
    child = arm.edit_bones.new("child")
    child.head, child.tail, child.parent = (0.05, 0.3, 0.1), (0.2, 0.5, 0.2), root
    child.use_inherit_rotation = False
    bpy.ops.object.mode_set(mode="OBJECT")
    rig = rig_from_armature(obj)
    assert rig.bones["child"].inherit_rotation is False
    from signgen.rigs.ik import matrix_to_quaternion
    basis = {}
    for name, axis, angle in (("root", (1, 2, 0.5), 0.7), ("child", (0, 1, 1), 0.4)):
        m = np.eye(4)
        m[:3, :3] = axis_angle_matrix(np.array(axis) / np.linalg.norm(axis), angle)
        basis[name] = m[None]
        obj.pose.bones[name].rotation_mode = "QUATERNION"
        obj.pose.bones[name].rotation_quaternion = matrix_to_quaternion(m[:3, :3])
    bpy.context.view_layer.update()
    posed = rig.pose(basis, frames=1)
    for name in ("root", "child"):
        assert np.allclose(posed[name][0], np.array(obj.pose.bones[name].matrix), atol=1e-5), name


def test_mesh_nose_is_the_same_point_in_both_rest_poses(shared_rigs):
    """The MPFB human exported in A-pose and in T-pose has one face: its measured nose tip,
    relative to the head bone, must be the same point. (Before the midline rule the T-pose
    export's most forward vertices were its eyes: 2.7 cm to the side, 3.6 cm higher.)"""
    from signgen.app.blender.rig_measures import mesh_nose

    offsets = {}
    for spec in ("mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb"):
        obj = load(spec, shared_rigs)
        bone_map = dict(detect_preset(rig_from_armature(obj)).mapped)
        head = obj.matrix_world @ obj.data.bones[bone_map["head"]].head_local
        offsets[spec] = np.asarray(mesh_nose(obj, bone_map)) - np.array(head)
    a, t = offsets.values()
    assert abs(a[0]) < 1e-3 and abs(t[0]) < 1e-3, offsets      # on the midline
    assert np.linalg.norm(a - t) < 2e-3, offsets                # measured: 0.0 mm


def test_one_character_signs_alike_from_its_a_pose_and_its_t_pose(shared_rigs, sequences):
    """The MPFB human exported in A-pose and in T-pose is one body: retargeted from the same
    signing, its shoulders, wrists and index tips must land at the same world points. Measured
    (2 sequences): <= 2.4 mm apart; before the clavicles were lowered to a hanging arm
    (rigs.shoulders) the T-pose rig signed with its shoulders shrugged 39 mm higher."""
    from signgen.app.blender.rig_measures import rig_nose
    from signgen.rigs.solver import RetargetOptions

    points = {}
    for spec in ("mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb"):
        obj = load(spec, shared_rigs)
        rig = rig_from_armature(obj)
        bone_map = dict(detect_preset(rig).mapped)
        options = RetargetOptions(rig_nose=rig_nose(obj, rig, bone_map))
        bones = [bone_map[f"{s}_{p}"] for s in ("left", "right") for p in ("upper_arm", "hand")]
        bones += [bone_map[f"{s}_index_3"] for s in ("left", "right")]
        for i, seq in enumerate(sequences):
            seq = seq.slice_frames(0, min(60, seq.num_frames))
            result = retarget(seq, rig, bone_map, options=options)
            posed = rig.pose(result.basis_matrices(), frames=seq.num_frames)
            points[spec, i] = np.stack([(rig.world_matrix @ posed[b])[:, :3, 3] for b in bones])
    for i in range(len(sequences)):
        apart = np.linalg.norm(points["mpfb_game_engine.glb", i]
                               - points["mpfb_game_engine_tpose.glb", i], axis=-1)
        assert apart.max() < 0.006, (i, apart.max(axis=1))
