"""The rig-layer KALS check without stepping the depsgraph: forward kinematics in numpy from the
baked channels (app.blender.baked_pose + rigs.rig_model.Rig.pose) against Blender's own
evaluation (`kals_layers.evaluate_joints`, one frame_set per frame) on every shared rig and the
default character, on a take retimed to 24 fps (subframes between keys) and one at 25 fps:
joints within 1e-4 shoulder widths on every frame, and the same KALS spans both ways."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core import roles  # noqa: E402
from signgen.core.io import load_keypoints  # noqa: E402
from signgen.app import take as pipeline  # noqa: E402
from signgen.app.blender import baked_pose, kals_layers  # noqa: E402

pytestmark = pytest.mark.bpy

ROOT = Path(__file__).resolve().parents[1]
RIG_FILES = ["mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb", "mpfb_mixamo.glb",
             "mpfb_openpose.glb", "mpfb_rigify.blend", "webxr_generic_hand_left.glb",
             "webxr_generic_hand_right.glb"]
START = 3


@pytest.fixture(scope="module")
def clip(shared_data):
    return load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[1]   # 111 frames


def _load(spec: str, shared_rigs: Path) -> bpy.types.Object:
    from signgen.app.blender.rig_files import load_rig_scene
    if spec == "default character":
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.signgen.add_default_character()
        return bpy.data.objects["SignGen Character"]
    return load_rig_scene(str(shared_rigs / spec))


def _both_routes(scene, rig, take, seq, fps):
    match = take.match
    points = roles.joint_points(match.bone_map)
    frames = pipeline.take_frames(START, seq.num_frames, fps, seq.fps)
    fitted = None
    if "left_upper_arm" not in match.bone_map:  # a hand rig: placed by the fitted joints
        from signgen.rigs.solver import retarget
        fitted = retarget(seq, match.rig, match.bone_map,
                          bone_properties=match.bone_properties).fitted_joints
    transform = kals_layers.canonical_transform(match.rig, match.bone_map, fitted, seq.joints)
    fk, fk_mask = kals_layers.fk_joints(rig, match.rig, points, frames)
    ref, ref_mask = kals_layers.evaluate_joints(scene, rig, points, frames)
    assert (fk_mask == ref_mask).all()
    error = np.abs(kals_layers.to_canonical(fk[:, fk_mask], transform)
                   - kals_layers.to_canonical(ref[:, ref_mask], transform)).max()
    return error


@pytest.mark.parametrize("fps", [24, 25])
@pytest.mark.parametrize("spec", RIG_FILES + ["default character"])
def test_fk_rig_layer_matches_the_depsgraph(addon, shared_rigs, clip, spec, fps):
    rig = _load(spec, shared_rigs)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps, 1.0
    bpy.context.view_layer.objects.active = rig
    kals_layers.RIG_EVALUATION = "auto"
    take = pipeline.retarget_and_bake(bpy.context, rig, clip,
                                      pipeline.TakeOptions(start_frame=START))
    evaluation = kals_layers.LAST_EVALUATION
    assert evaluation.route == "fk", evaluation.reason
    assert evaluation.checked_error <= 1e-4
    error = _both_routes(scene, rig, take, clip, fps)
    assert error <= 1e-4, (spec, error)

    # The same take checked the old way: identical KALS spans on the rig layer.
    kals_layers.RIG_EVALUATION = "depsgraph"
    try:
        again = pipeline.retarget_and_bake(bpy.context, rig, clip,
                                           pipeline.TakeOptions(start_frame=START))
    finally:
        kals_layers.RIG_EVALUATION = "auto"
    assert kals_layers.LAST_EVALUATION.route == "depsgraph"
    fk_spans = [s.to_dict() for s in take.kals.rig.spans]
    ref_spans = [s.to_dict() for s in again.kals.rig.spans]
    assert [(s["rule"], s["joint"], s["start"], s["end"]) for s in fk_spans] == \
        [(s["rule"], s["joint"], s["start"], s["end"]) for s in ref_spans]
    for a, b in zip(fk_spans, ref_spans):
        assert a["peak"] == pytest.approx(b["peak"], rel=1e-3, abs=1e-3)
    assert (take.kals.rig.frame_valid == again.kals.rig.frame_valid).all()


def test_the_check_notices_a_pose_fk_cannot_see(addon, shared_rigs, clip):
    """A constraint the FK model does not follow (a Damped Track on the forearm): the one-frame
    check sees the disagreement and the rig layer comes from the depsgraph."""
    rig = _load("mpfb_game_engine.glb", shared_rigs)
    bpy.context.view_layer.objects.active = rig
    take = pipeline.retarget_and_bake(bpy.context, rig, clip,
                                      pipeline.TakeOptions(start_frame=START))
    forearm = take.match.bone_map["right_forearm"]
    bpy.ops.object.empty_add(location=(2.0, -3.0, 1.0))
    con = rig.pose.bones[forearm].constraints.new("DAMPED_TRACK")
    con.target = bpy.context.object
    bpy.context.view_layer.objects.active = rig
    take = pipeline.retarget_and_bake(bpy.context, rig, clip,
                                      pipeline.TakeOptions(start_frame=START))
    evaluation = kals_layers.LAST_EVALUATION
    assert evaluation.route == "depsgraph" and "off by" in evaluation.reason, evaluation


def test_nla_takes_and_animated_objects_use_the_depsgraph(addon, shared_rigs, clip):
    rig = _load("mpfb_game_engine.glb", shared_rigs)
    bpy.context.view_layer.objects.active = rig
    pipeline.retarget_and_bake(bpy.context, rig, clip,
                               pipeline.TakeOptions(start_frame=START, output_mode='NLA'))
    assert kals_layers.LAST_EVALUATION.route == "depsgraph"
    assert "NLA" in kals_layers.LAST_EVALUATION.reason
    with pytest.raises(baked_pose.Unsupported, match="no active action"):
        baked_pose.baked_basis(rig, np.arange(3.0))


def test_kept_user_action_and_earlier_nla_takes(addon, shared_rigs, clip):
    """What the safety rules leave on a rig: an ACTION take parks the user's action on a MUTED
    'SignGen kept' track (FK still follows: nothing blends under the take); an NLA take leaves
    no active action and that track unmuted below the take, so a later ACTION take has NLA
    tracks playing under it: the depsgraph, which sees them."""
    rig = _load("mpfb_game_engine.glb", shared_rigs)
    bpy.context.view_layer.objects.active = rig
    pipeline.retarget_and_bake(bpy.context, rig, clip, pipeline.TakeOptions(start_frame=START))
    take = pipeline.retarget_and_bake(bpy.context, rig, clip,
                                      pipeline.TakeOptions(start_frame=START))
    tracks = rig.animation_data.nla_tracks
    assert len(tracks) and all(t.mute for t in tracks)   # the kept user action, muted
    assert kals_layers.LAST_EVALUATION.route == "fk", kals_layers.LAST_EVALUATION.reason
    assert _both_routes(bpy.context.scene, rig, take, clip,
                        pipeline.scene_fps(bpy.context.scene)) <= 1e-4
    pipeline.retarget_and_bake(bpy.context, rig, clip,
                               pipeline.TakeOptions(start_frame=START, output_mode='NLA'))
    assert rig.animation_data.action is None
    assert kals_layers.LAST_EVALUATION.route == "depsgraph"
    pipeline.retarget_and_bake(bpy.context, rig, clip, pipeline.TakeOptions(start_frame=START))
    assert any(not t.mute and len(t.strips) for t in rig.animation_data.nla_tracks)
    assert kals_layers.LAST_EVALUATION.route == "depsgraph"
    assert "NLA" in kals_layers.LAST_EVALUATION.reason


def test_euler_and_quaternion_channels_match_mathutils():
    from mathutils import Euler, Quaternion
    rng = np.random.default_rng(0)
    angles = rng.uniform(-3, 3, size=(5, 3))
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        ours = baked_pose._euler_matrices(angles, order)
        for a, m in zip(angles, ours):
            assert np.allclose(m, np.array(Euler(a, order).to_matrix()), atol=1e-6), order
    q = rng.normal(size=(5, 4)) * 3
    from signgen.rigs.ik import quaternion_to_matrix   # what baked_pose poses quaternions with
    for row, m in zip(q, quaternion_to_matrix(q)):
        assert np.allclose(m, np.array(Quaternion(row).normalized().to_matrix()), atol=1e-6)


@pytest.mark.parametrize("spec", ["default character", "mpfb_game_engine.glb"])
def test_bulk_rig_reader_reads_what_bone_by_bone_reads(addon, shared_rigs, spec):
    from signgen.app.blender.blender_rig import _matrix, rig_from_armature
    obj = _load(spec, shared_rigs)
    rig = rig_from_armature(obj)
    assert list(rig.bones) == [b.name for b in obj.data.bones] or set(rig.bones) == \
        {b.name for b in obj.data.bones}
    for b in obj.data.bones:
        assert np.array_equal(rig.bones[b.name].matrix, _matrix(b.matrix_local)), b.name
        assert np.array_equal(rig.bones[b.name].head, np.array(b.head_local, float))
        assert np.array_equal(rig.bones[b.name].tail, np.array(b.tail_local, float))
        assert rig.bones[b.name].children == [c.name for c in b.children] or \
            sorted(rig.bones[b.name].children) == sorted(c.name for c in b.children)
    # constraints, limits and flags, read only for bones that have some, against every bone
    # read one by one (and one IK limit and lock set here, so that path is exercised)
    from signgen.app.blender.blender_rig import _copy_rotations, _copy_sources, _rotation_limits
    flagged = obj.pose.bones[rig_bone_with_children(rig)]
    flagged.use_ik_limit_y, flagged.ik_min_y, flagged.ik_max_y, flagged.lock_ik_z = True, -0.5, 0.25, True
    rig = rig_from_armature(obj)
    assert rig.bones[flagged.name].rotation_limits == {"y": (-0.5, 0.25), "z": (0.0, 0.0)}
    constrained = 0
    for b in obj.data.bones:
        pb, bone = obj.pose.bones[b.name], rig.bones[b.name]
        constrained += len(pb.constraints) > 0
        assert bone.parent == (b.parent.name if b.parent else None)
        assert bone.inherit_rotation == b.use_inherit_rotation
        assert bone.copy_sources == _copy_sources(obj, pb), b.name
        assert bone.copy_rotations == _copy_rotations(obj, pb), b.name
        assert bone.rotation_limits == _rotation_limits(pb), b.name
    if spec == "default character":
        assert constrained > 100      # Rigify: the constraint path is exercised


def rig_bone_with_children(rig) -> str:
    return next(name for name, bone in rig.bones.items() if bone.children)


def test_sign_press_checks_on_the_current_frame(addon, shared_rigs, clip):
    """The usual case (the playhead on the take's first frame): one evaluation, there."""
    rig = _load("mpfb_game_engine.glb", shared_rigs)
    bpy.context.view_layer.objects.active = rig
    bpy.context.scene.frame_set(1)
    pipeline.retarget_and_bake(bpy.context, rig, clip, pipeline.TakeOptions(start_frame=1))
    evaluation = kals_layers.LAST_EVALUATION
    assert evaluation.route == "fk" and evaluation.reason == "checked on frame 1"
    assert bpy.context.scene.frame_current == 1
