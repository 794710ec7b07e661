"""bake_result on real armatures: new action per take, old action kept, exact values, resampling,
Euler continuity, Rigify FK controls, and clear errors for linked / override / Edit-mode rigs."""
from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402
import mathutils  # noqa: E402

from signgen.app.blender import actions as act  # noqa: E402
from signgen.app.blender import bake  # noqa: E402

ARM_BONES = ("upperarm_l", "lowerarm_l", "hand_l", "index_01_l", "index_02_l", "thumb_01_r")


def _fresh() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _import_glb(path: Path):
    _fresh()
    bpy.ops.import_scene.gltf(filepath=str(path))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1, f"{path}: expected one armature"
    return arms[0]


@pytest.fixture
def mpfb(shared_rigs: Path):
    obj = _import_glb(shared_rigs / "mpfb_game_engine.glb")
    yield obj
    _fresh()


@pytest.fixture(scope="module")
def rigify_file(tmp_path_factory) -> Path:
    """Blender's own generated Rigify human, saved once so each test can reopen it."""
    _fresh()
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    bpy.ops.pose.rigify_generate()
    path = tmp_path_factory.mktemp("rigify") / "rigify_human.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    _fresh()
    return path


def _append_rig(path: Path, name: str):
    """Append one armature object from a .blend into a fresh scene (no file-load handlers)."""
    _fresh()
    with bpy.data.libraries.load(str(path), link=False) as (src, dst):
        dst.objects = [name]
    obj = dst.objects[0]
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _swept_rotations(bones, num_frames: int, seed: int = 0, turns: float = 1.2):
    """Smooth real-valued test motion: each bone turns up to `turns` * 180 deg about its axis."""
    rng = np.random.default_rng(seed)
    out = {}
    for b in bones:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.linspace(0.0, turns * np.pi, num_frames) + rng.uniform(-0.3, 0.3)
        out[b] = np.concatenate([np.cos(angle / 2)[:, None],
                                 np.sin(angle / 2)[:, None] * axis], axis=1)
    return out


def _angle(a, b) -> float:
    angle = a.rotation_difference(b).angle
    return min(angle, 2 * np.pi - angle)


def _result(rotations, fps=25.0, root_location=None):
    return types.SimpleNamespace(rotations=rotations, root_location=root_location, fps=fps)


def _curve_values(action, path: str, channels: int) -> np.ndarray:
    cols = []
    for k in range(channels):
        curve = act.find_fcurve(action, path, k)
        assert curve is not None, f"missing F-curve {path}[{k}]"
        cols.append(act.read_keys(curve)[1])
    return np.stack(cols, axis=1)


def _same_rotation(q_a: np.ndarray, q_b: np.ndarray, atol: float = 1e-5) -> bool:
    return bool(np.all(np.abs(np.abs(np.einsum("ij,ij->i", q_a, q_b)) - 1.0) < atol))


def test_bake_creates_new_action_and_keeps_the_old_one(mpfb):
    # The user's own animation: one key on the hand.
    pose_bone = mpfb.pose.bones["hand_l"]
    pose_bone.rotation_quaternion = (0.9, 0.1, 0.3, 0.0)
    pose_bone.keyframe_insert("rotation_quaternion", frame=5)
    old = mpfb.animation_data.action
    old_name, old_values = old.name, _curve_values(old, 'pose.bones["hand_l"].rotation_quaternion', 4)

    new = bake.bake_result(mpfb, _result(_swept_rotations(ARM_BONES, 40)), action_name="Guten Tag",
                           scene_fps=25)
    assert new.name == "Guten Tag" and new is not old
    assert mpfb.animation_data.action is new
    if act.has_slotted_actions():  # 4.4+: the take is bound through an object slot
        assert mpfb.animation_data.action_slot is not None and \
            mpfb.animation_data.action_slot.identifier.startswith("OB")
    # The old action survives untouched on a muted NLA track.
    assert bpy.data.actions.get(old_name) is old
    tracks = bake.signgen_tracks(mpfb)
    assert [t.strips[0].action for t in tracks] == [old] and tracks[0].mute
    np.testing.assert_allclose(
        _curve_values(old, 'pose.bones["hand_l"].rotation_quaternion', 4), old_values)


def test_two_takes_coexist_with_unique_names(mpfb):
    first = bake.bake_result(mpfb, _result(_swept_rotations(ARM_BONES, 30, seed=1)),
                             action_name="Wetter", scene_fps=25)
    second = bake.bake_result(mpfb, _result(_swept_rotations(ARM_BONES, 50, seed=2)),
                              action_name="Wetter", scene_fps=25)
    assert first.name == "Wetter" and second.name == "Wetter (2)"
    assert bpy.data.actions.get("Wetter") is first and first.users >= 1
    assert mpfb.animation_data.action is second
    assert tuple(first.frame_range) == (1.0, 30.0) and tuple(second.frame_range) == (1.0, 50.0)
    assert [t.strips[0].action for t in bake.signgen_tracks(mpfb)] == [first]


def test_fcurve_values_equal_the_result_and_evaluate_on_the_pose(mpfb):
    rotations = _swept_rotations(ARM_BONES, 60, seed=3)
    rotations["hand_l"] = -rotations["hand_l"]  # a sign flip in the input must not matter
    rotations["hand_l"][20:] *= -1.0
    action = bake.bake_result(mpfb, _result(rotations), action_name="values", start_frame=10,
                              scene_fps=25)
    for bone, q in rotations.items():
        path = f'pose.bones["{bone}"].rotation_quaternion'
        keyed = _curve_values(action, path, 4)
        assert keyed.shape == (60, 4)
        assert _same_rotation(keyed, q)
        # Sign continuity: no consecutive keys in opposite hemispheres.
        assert np.all(np.einsum("ij,ij->i", keyed[1:], keyed[:-1]) > 0)
        frames = act.read_keys(act.find_fcurve(action, path, 0))[0]
        np.testing.assert_array_equal(frames, np.arange(10, 70))
    scene = bpy.context.scene
    for frame in (10, 37, 69):
        scene.frame_set(frame)
        for bone, q in rotations.items():
            got = np.array(mpfb.pose.bones[bone].rotation_quaternion)
            assert abs(abs(np.dot(got, q[frame - 10])) - 1.0) < 1e-5, (bone, frame)


@pytest.mark.parametrize("scene_fps", [30.0, 24.0, 50.0])
def test_resampling_keeps_duration_and_motion(mpfb, scene_fps):
    num = 101  # 4 s at 25 fps
    rotations = _swept_rotations(ARM_BONES[:2], num, seed=4)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(scene_fps), 1.0
    action = bake.bake_result(mpfb, _result(rotations), action_name="fps")  # scene fps used
    start, end = action.frame_range
    assert start == 1.0
    assert abs((end - start) / scene_fps - (num - 1) / 25.0) <= 1.0 / scene_fps
    # A keyed frame at time t equals the source slerped at t.
    q_src = rotations["upperarm_l"]
    keyed = _curve_values(action, 'pose.bones["upperarm_l"].rotation_quaternion', 4)
    for k in (0, 7, len(keyed) - 1):
        pos = k * 25.0 / scene_fps
        lo = int(np.floor(pos))
        hi = min(lo + 1, num - 1)
        expect = bake.slerp(q_src[lo:lo + 1], q_src[hi:hi + 1], np.array([pos - lo]))[0]
        assert abs(abs(np.dot(keyed[k], expect)) - 1.0) < 1e-5
    assert action["signgen_scene_fps"] == scene_fps


def test_euler_bones_have_no_flips_and_match_the_rotation(mpfb):
    # Two full turns: a naive to_euler() jumps by ~360 deg or to the equivalent triple.
    rotations = _swept_rotations(("lowerarm_l", "hand_l"), 120, seed=5, turns=4.0)
    mpfb.pose.bones["lowerarm_l"].rotation_mode = "XYZ"
    mpfb.pose.bones["hand_l"].rotation_mode = "ZXY"
    action = bake.bake_result(mpfb, _result(rotations), action_name="euler", scene_fps=25)
    for bone, mode in (("lowerarm_l", "XYZ"), ("hand_l", "ZXY")):
        euler = _curve_values(action, f'pose.bones["{bone}"].rotation_euler', 3)
        assert act.find_fcurve(action, f'pose.bones["{bone}"].rotation_quaternion', 0) is None
        step = np.degrees(np.abs(np.diff(euler, axis=0))).max()
        # The motion turns 4*180/119 ~ 6 deg a frame; a flip would show as >= 90 deg.
        assert step < 30.0, f"{bone}: Euler jump of {step:.1f} deg"
        back = np.array([mathutils.Euler(e, mode).to_quaternion() for e in euler])
        assert _same_rotation(back, rotations[bone], atol=1e-4)


def test_root_location_is_keyed_on_the_named_bone(mpfb):
    rotations = _swept_rotations(("upperarm_l",), 20, seed=6)
    loc = np.stack([np.linspace(0, 0.2, 20), np.zeros(20), np.linspace(0, -0.1, 20)], axis=1)
    action = bake.bake_result(mpfb, _result(rotations, root_location=loc), action_name="root",
                              scene_fps=25, root_bone="Root")
    np.testing.assert_allclose(_curve_values(action, 'pose.bones["Root"].location', 3), loc,
                               atol=1e-6)


def test_missing_bones_and_bad_shapes_are_clear_errors(mpfb):
    with pytest.raises(bake.BakeError, match="no pose bones.*upper_arm_fk.L"):
        bake.bake_result(mpfb, _result({"upper_arm_fk.L": np.tile([1.0, 0, 0, 0], (5, 1))}),
                         action_name="x")
    with pytest.raises(bake.BakeError, match="finite"):
        bake.bake_result(mpfb, _result({"hand_l": np.full((5, 4), np.nan)}), action_name="x")
    with pytest.raises(bake.BakeError, match="no bone rotations"):
        bake.bake_result(mpfb, _result({}), action_name="x")
    assert bpy.data.actions.get("x") is None  # nothing half-made is left behind


def test_edit_mode_rig_is_refused(mpfb):
    bpy.context.view_layer.objects.active = mpfb
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        with pytest.raises(bake.BakeError, match="Edit mode"):
            bake.bake_result(mpfb, _result(_swept_rotations(ARM_BONES, 5)), action_name="edit")
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_linked_and_override_rigs_are_refused(mpfb, tmp_path):
    library = tmp_path / "library_rig.blend"
    mpfb.name = "LibRig"
    bpy.ops.wm.save_as_mainfile(filepath=str(library))
    _fresh()
    with bpy.data.libraries.load(str(library), link=True) as (src, dst):
        dst.objects = ["LibRig"]
    linked = dst.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    rotations = _result({"upperarm_l": np.tile([1.0, 0, 0, 0], (5, 1))})
    with pytest.raises(bake.BakeError, match="linked from .*library_rig.blend"):
        bake.bake_result(linked, rotations, action_name="linked")
    override = linked.override_create(remap_local_usages=True)
    assert override.override_library is not None
    with pytest.raises(bake.BakeError, match="library override"):
        bake.bake_result(override, rotations, action_name="override")
    assert not [a for a in bpy.data.actions if a.name in ("linked", "override")]


def test_rigify_keys_fk_controls_and_switches_limbs_to_fk(rigify_file):
    rig = _append_rig(rigify_file, "rig")
    assert bake.is_rigify_rig(rig)
    # A result addressed to the deform/ORG bones (how a generic solver sees the rig).
    rotations = _swept_rotations(("DEF-upper_arm.L", "ORG-forearm.L", "DEF-f_index.01.L",
                                  "ORG-shoulder.R"), 30, seed=7, turns=0.4)
    assert bake.rigify_control(rig, "DEF-upper_arm.L") == "upper_arm_fk.L"
    assert bake.rigify_control(rig, "DEF-upper_arm.L.001") == "DEF-upper_arm.L.001"
    action = bake.bake_result(rig, _result(rotations), action_name="rigify", scene_fps=25)
    for control in ("upper_arm_fk.L", "forearm_fk.L", "f_index.01.L"):
        assert act.find_fcurve(action, f'pose.bones["{control}"].rotation_quaternion', 0), control
    # Rigify's shoulder controls rotate in YXZ Euler: keyed as Euler, not quaternion.
    assert rig.pose.bones["shoulder.R"].rotation_mode == "YXZ"
    assert act.find_fcurve(action, 'pose.bones["shoulder.R"].rotation_euler', 2)
    switches = [pb.name for pb in rig.pose.bones if "IK_FK" in pb.keys()]
    assert {"upper_arm_parent.L", "upper_arm_parent.R", "thigh_parent.L"} <= set(switches)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    scene = bpy.context.scene
    scene.frame_set(1)
    rest_def = rig.evaluated_get(depsgraph).pose.bones["DEF-upper_arm.L"].matrix.copy()
    scene.frame_set(30)
    assert all(rig.pose.bones[s]["IK_FK"] == 1.0 for s in switches)
    # The FK control now drives the ORG bone (which the deform bones follow; DEF-upper_arm.L
    # itself shares the twist with its .001 segment) and the deform bone has moved.
    evaluated = rig.evaluated_get(bpy.context.evaluated_depsgraph_get())
    fk = evaluated.pose.bones["upper_arm_fk.L"].matrix.to_quaternion()
    org = evaluated.pose.bones["ORG-upper_arm.L"].matrix.to_quaternion()
    deform = evaluated.pose.bones["DEF-upper_arm.L"].matrix.to_quaternion()
    assert _angle(fk, org) < np.radians(0.5)
    assert _angle(rest_def.to_quaternion(), deform) > np.radians(5)
    _fresh()


def test_long_bake_writes_every_curve_whole(mpfb):
    """Speed is the benchmark's job (bench/bench_retarget.py, no timed test); here a long bake
    of 50 bones x 500 frames writes every curve with every key."""
    bones = [b.name for b in mpfb.pose.bones][:50]
    rotations = _swept_rotations(bones, 500, seed=8)
    action = bake.bake_result(mpfb, _result(rotations), action_name="long", scene_fps=25)
    curves = act.action_fcurves(action)
    assert len(curves) == 4 * len(bones)
    assert all(len(c.keyframe_points) == 500 for c in curves)


def test_bone_locations_and_preset_switches_are_keyed(shared_rigs):
    # The WebXR hand is flat (every bone a root): the solver moves its bones by location.
    obj = _import_glb(shared_rigs / "webxr_generic_hand_left.glb")
    bones = [b.name for b in obj.pose.bones][:3]
    rotations = _swept_rotations(bones, 12, seed=9, turns=0.2)
    locations = {b: np.stack([np.linspace(0, 0.01 * (i + 1), 12)] * 3, axis=1)
                 for i, b in enumerate(bones)}
    res = _result(rotations)
    res.locations = locations
    res.bone_properties = {bones[0]: {"my_switch": 1.0}}
    action = bake.bake_result(obj, res, action_name="flat", scene_fps=25)
    for bone in bones:
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].location'
        np.testing.assert_allclose(_curve_values(action, path, 3), locations[bone], atol=1e-6)
    switch = act.find_fcurve(action, f'pose.bones["{bones[0]}"]["my_switch"]')
    assert switch is not None and switch.evaluate(5) == 1.0
    bpy.context.scene.frame_set(6)
    np.testing.assert_allclose(obj.pose.bones[bones[1]].location, locations[bones[1]][5],
                               atol=1e-6)
    with pytest.raises(bake.BakeError, match="no pose bone 'nope'"):
        res.bone_properties = {"nope": {"IK_FK": 1.0}}
        bake.bake_result(obj, res, action_name="bad", scene_fps=25)
    _fresh()


def test_nla_tweak_mode_is_refused(mpfb):
    first = bake.bake_result(mpfb, _result(_swept_rotations(ARM_BONES, 5)), action_name="a",
                             scene_fps=25)
    anim = mpfb.animation_data
    slot = getattr(anim, "action_slot", None)  # None before 4.4's slotted actions
    strip = anim.nla_tracks.new().strips.new("a", 1, first)
    if slot is not None:
        strip.action_slot = slot
    anim.action = None
    anim.use_tweak_mode = True
    try:
        assert anim.use_tweak_mode
        with pytest.raises(bake.BakeError, match="tweak mode"):
            bake.bake_result(mpfb, _result(_swept_rotations(ARM_BONES, 5)), action_name="b")
    finally:
        anim.use_tweak_mode = False
    assert bpy.data.actions.get("b") is None


def test_resampling_takes_the_nearer_frame_across_a_flip():
    """Retimed (25 -> 24/30 fps) keys between two source frames where a bone flips (turns
    > FLIP_DEG) are the nearer source frame for every bone, not a slerp that poses a forearm
    and its hand halfway through their flips apart (wrist angles no frame has); elsewhere
    the keys are the slerp."""
    T = 6
    angle = np.radians([0, 10, 20, 200, 210, 220])       # bone 0 flips 180 deg between 2 and 3
    flipping = np.stack([np.cos(angle / 2), np.zeros(T), np.zeros(T), np.sin(angle / 2)], -1)
    slow = np.stack([np.cos(angle / 20), np.sin(angle / 20), np.zeros(T), np.zeros(T)], -1)
    positions = bake.resample_times(T, 25.0, 30.0)
    out = bake.resample_quaternions(np.stack([flipping, slow]), positions)
    for k, pos in enumerate(positions):
        lo = int(np.floor(pos))
        if 2 < pos < 3:      # inside the flip: the nearer source frame, both bones
            near = int(round(pos))
            for bone, q in enumerate((flipping, slow)):
                assert abs(abs(np.dot(out[bone, k], q[near])) - 1.0) < 1e-12, (pos, bone)
        elif pos != lo:      # elsewhere the slerp
            hi = min(lo + 1, T - 1)
            expect = bake.slerp(slow[lo:lo + 1], slow[hi:hi + 1], np.array([pos - lo]))[0]
            assert abs(abs(np.dot(out[1, k], expect)) - 1.0) < 1e-12, pos
    assert any(2 < p < 3 for p in positions)
