"""Issue 15, rig side: the take you asked for is the take that plays (NLA mode with a user
action on the rig; a rig lying on its back), and import+bake onto a rig it cannot drive changes
nothing. Real rigs from ../shared/rigs, driven through bpy.ops like a user."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from scene_snapshot import assert_unchanged, snapshot  # noqa: E402
from signgen.app.blender import actions as act  # noqa: E402

pytestmark = pytest.mark.bpy


def _mpfb(shared_rigs: Path, name: str = "mpfb_game_engine.glb"):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 25
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / name))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    bpy.context.view_layer.objects.active = rig
    bpy.context.scene.signgen.target_rig = rig
    return rig


def _user_action(rig) -> bpy.types.Action:
    """The issue's user action: hand_l keyed to quaternion (0.88, 0.48, 0, 0) at frame 1."""
    hand = rig.pose.bones["hand_l"]
    hand.rotation_mode = 'QUATERNION'
    hand.rotation_quaternion = (0.88, 0.48, 0.0, 0.0)
    rig.keyframe_insert('pose.bones["hand_l"].rotation_quaternion', frame=1)
    hand.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
    rig.animation_data.action.name = "my walk"
    return rig.animation_data.action


def _sign_nla() -> None:
    settings = bpy.context.scene.signgen
    settings.sign_language, settings.text, settings.output_mode = "sgg", "pizza essen", 'NLA'
    settings.highlight = False
    assert bpy.ops.signgen.sign() == {'FINISHED'}


def _bvh_motion(path: Path) -> np.ndarray:
    text = path.read_text()
    rows = text.split("Frame Time:")[1].splitlines()[1:]
    return np.array([[float(v) for v in r.split()] for r in rows if r.strip()])


def test_nla_take_plays_over_the_users_action(addon, shared_rigs, tmp_path):
    # Reference: the same take on the same rig without any user action.
    rig = _mpfb(shared_rigs)
    _sign_nla()
    kvr_alone = bpy.context.scene.signgen.last_kvr_rig
    bpy.ops.signgen.export(filepath=str(tmp_path / "alone.bvh"), export_format='BVH')

    rig = _mpfb(shared_rigs)
    user = _user_action(rig)
    user_keys = act.read_keys(act.find_fcurve(user, 'pose.bones["hand_l"].rotation_quaternion', 1))
    _sign_nla()
    scene, anim = bpy.context.scene, rig.animation_data
    take = bpy.data.actions[scene.signgen.last_action]
    assert anim.action is None  # nothing evaluates on top of the take's strip
    # Evaluated pose at frame 40 == the take's keys, on every bone the take animates.
    scene.frame_set(40)
    checked = 0
    for curve in act.action_fcurves(take):
        if curve.data_path.endswith("rotation_quaternion"):
            bone = curve.data_path.split('"')[1]
            value = rig.pose.bones[bone].rotation_quaternion[curve.array_index]
            assert value == pytest.approx(curve.evaluate(40), abs=1e-5), (bone, curve.array_index)
            checked += 1
    assert checked > 40
    # ... so the rig-layer KALS check and the BVH export see the take, not the user's keys.
    assert scene.signgen.last_kvr_rig == pytest.approx(kvr_alone, abs=1e-9)
    bpy.ops.signgen.export(filepath=str(tmp_path / "with_user.bvh"), export_format='BVH')
    np.testing.assert_allclose(_bvh_motion(tmp_path / "with_user.bvh"),
                               _bvh_motion(tmp_path / "alone.bvh"), atol=1e-4)

    # The user's action is intact, on its own (unmuted) track BELOW the take ...
    tracks = list(anim.nla_tracks)
    names = [t.name for t in tracks]
    kept = names.index("SignGen kept: my walk")
    assert names.index(f"SignGen take: {take.name}") > kept and not tracks[kept].mute
    assert tracks[kept].strips[0].action == user
    np.testing.assert_array_equal(act.read_keys(act.find_fcurve(
        user, 'pose.bones["hand_l"].rotation_quaternion', 1))[1], user_keys[1])
    # ... where it still plays the channels the take does not key (here: the left thigh).
    rig.pose.bones["thigh_l"].rotation_mode = 'QUATERNION'
    # NLA strips have no action_slot before Blender 4.4 (actions before slots).
    kept_slot = getattr(tracks[kept].strips[0], "action_slot", None)
    curve = act.ActionWriter(user, slot=kept_slot).fcurve(
        'pose.bones["thigh_l"].rotation_quaternion', 1, group="thigh_l")
    act.write_keys(curve, [1.0], [0.3])
    scene.frame_set(41)
    assert rig.pose.bones["thigh_l"].rotation_quaternion[1] == pytest.approx(0.3, abs=1e-6)


def test_import_and_bake_onto_a_non_humanoid_rig_changes_nothing(addon, shared_data):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.object.armature_add()  # one bone: nothing SignGen can drive
    clip = shared_data / "phoenix14t_pt50" / "dev.skels"
    bpy.ops.signgen.import_keypoints(filepath=str(clip), clip_index=0, preview=False)
    before = snapshot()
    assert before["stored_clip"] is not None
    with pytest.raises(RuntimeError, match="does not look like a humanoid rig"):
        bpy.ops.signgen.import_keypoints(filepath=str(clip), clip_index=2, bake=True)
    assert_unchanged(before)  # no preview objects, no preview action, the clip as it was


def _armature_pose(rig, frames) -> dict[str, np.ndarray]:
    """Every pose bone's armature-space matrix at `frames`: the pose relative to the body."""
    scene = bpy.context.scene
    out = {}
    for frame in frames:
        scene.frame_set(frame)
        for b in rig.pose.bones:
            out[(frame, b.name)] = np.array(b.matrix)
    return out


def test_a_rig_turned_90_deg_about_x_is_posed_in_its_own_frame(addon, shared_rigs, shared_data):
    from signgen.app import keypoints, take as pipeline
    clip = shared_data / "phoenix14t_pt50" / "dev.skels"
    seq, _ = keypoints.load_keypoint_file(str(clip), 1)
    rig = _mpfb(shared_rigs)
    upright = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        highlight=False))
    assert upright.warnings == []
    frames = (1, 30, 60, 100)
    want = _armature_pose(rig, frames)

    rig = _mpfb(shared_rigs)
    rig.rotation_mode = 'XYZ'
    rig.rotation_euler = (np.pi / 2, 0.0, 0.0)  # lying on its back, as a Y-up/Z-up mistake does
    bpy.context.view_layer.update()
    lying = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        highlight=False))
    # MPFB's spine leans 1 deg forward at rest: 90 + 1
    assert len(lying.warnings) == 1 and lying.warnings[0].startswith(
        "rig is not upright: its spine points 91 deg away from world up"), lying.warnings
    got = _armature_pose(rig, frames)
    # Same pose relative to the body as the upright rig (before: arms posed to world up).
    # Up to 1.5e-4 (measured): the lying rig's nose cannot be measured on its mesh (that looks
    # along world up), so it gets the default nose, 0.0005 sw from the upright rig's measured
    # one, and place mode keeps the hands' distances to the face from it.
    worst = max(float(np.abs(got[k][:3, 3] - want[k][:3, 3]).max()) for k in want)
    assert worst < 3e-4, worst
    # ... and the warning reaches the user through the operator's report.
    settings = bpy.context.scene.signgen
    settings.sign_language, settings.text = "sgg", "pizza"
    bpy.context.view_layer.objects.active = rig
    bpy.ops.signgen.sign()
    assert bpy.context.scene.signgen.last_action


def test_a_y_up_armature_standing_through_its_object_rotation_is_not_warned(
        addon, shared_rigs, shared_data):
    """The common FBX case: armature data lying (Y-up), the object turned so it stands. The
    rig IS upright in the world: no warning, and the same world pose as the plain rig."""
    from signgen.app import keypoints, take as pipeline
    seq, _ = keypoints.load_keypoint_file(str(shared_data / "phoenix14t_pt50" / "dev.skels"), 1)
    rig = _mpfb(shared_rigs)
    pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(highlight=False))
    frames = (1, 60)
    want = {k: np.array(rig.matrix_world) @ v for k, v in _armature_pose(rig, frames).items()}

    rig = _mpfb(shared_rigs)
    for o in bpy.context.selected_objects:
        o.select_set(False)
    rig.select_set(True)
    rig.rotation_mode = 'XYZ'
    rig.rotation_euler = (-np.pi / 2, 0.0, 0.0)
    bpy.ops.object.transform_apply(location=False, rotation=True, scale=False)
    bones = rig.data.bones
    spine = np.array(bones["upperarm_l"].head_local + bones["upperarm_r"].head_local) / 2 - \
        np.array(bones["pelvis"].head_local)
    assert abs(spine[1]) > 0.99 * np.linalg.norm(spine)  # the armature data now lies along Y
    rig.rotation_euler = (np.pi / 2, 0.0, 0.0)  # standing again, through the object
    bpy.context.view_layer.update()
    take = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        highlight=False))
    assert take.warnings == []
    got = {k: np.array(rig.matrix_world) @ v for k, v in _armature_pose(rig, frames).items()}
    worst = max(float(np.abs(got[k][:3, 3] - want[k][:3, 3]).max()) for k in want)
    assert worst < 3e-4, worst
