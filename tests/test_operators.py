"""The signgen.* operators, driven through bpy.ops on factory-startup scenes with real rigs
(SignGen's default Rigify character, the MPFB rigs in ../shared/rigs) and real keypoint files."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core.io import load_keypoints  # noqa: E402
from signgen.core.skeleton import JOINT_INDEX, canonical_to_blender  # noqa: E402
from signgen.app import keypoints  # noqa: E402
from signgen.app import take as pipeline  # noqa: E402
from signgen.app.errors import SignGenError  # noqa: E402
from signgen.app.blender.preview import PREVIEW_OFFSET, PREVIEW_SCALE  # noqa: E402

pytestmark = pytest.mark.bpy


@pytest.fixture(scope="module")
def character_blend(addon, tmp_path_factory) -> Path:
    """The default character, generated once (Rigify takes seconds) and reopened per test."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.signgen.add_default_character()
    path = tmp_path_factory.mktemp("character") / "character.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


@pytest.fixture
def character(character_blend):
    bpy.ops.wm.open_mainfile(filepath=str(character_blend), load_ui=False)
    rig = bpy.data.objects["SignGen Character"]
    bpy.context.view_layer.objects.active = rig
    return rig


@pytest.fixture
def skels(shared_data) -> Path:
    return shared_data / "phoenix14t_pt50" / "dev.skels"


def _world(rig, bone: str) -> np.ndarray:
    return np.array(rig.matrix_world @ rig.pose.bones[bone].head)


def snapshot() -> tuple:
    """What a failed operator must not change."""
    scene = bpy.context.scene
    rigs = {o.name: (o.animation_data.action.name if o.animation_data and o.animation_data.action
                     else None,
                     tuple(t.name for t in o.animation_data.nla_tracks) if o.animation_data
                     else ())
            for o in bpy.data.objects if o.type == 'ARMATURE'}
    return (tuple(sorted(o.name for o in bpy.data.objects)),
            tuple(sorted(a.name for a in bpy.data.actions)), tuple(sorted(rigs.items())),
            scene.frame_start, scene.frame_end, scene.render.fps,
            "signgen_keypoints" in scene, len(scene.signgen.violations))


def test_import_skels_stores_clip_and_animates_preview(addon, skels):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 25
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=1)
    expected = load_keypoints(skels)[1]
    stored = keypoints.stored_sequence(scene)
    assert stored.num_frames == expected.num_frames
    np.testing.assert_allclose(stored.joints, expected.joints, atol=1e-6)
    assert "2/5" in scene.signgen.keypoints_label
    # The preview empty of the right wrist sits where the data puts it, frame by frame.
    empty = bpy.data.objects["SGN right_wrist"]
    j = JOINT_INDEX["right_wrist"]
    for frame in (0, 40, expected.num_frames - 1):
        scene.frame_set(1 + frame)
        want = np.array(PREVIEW_OFFSET) + PREVIEW_SCALE * canonical_to_blender(
            expected.joints[frame, j])
        np.testing.assert_allclose(np.array(empty.matrix_world.translation), want, atol=1e-4)
    # Importing again replaces the preview instead of piling up objects.
    count = len(bpy.data.objects)
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=2)
    assert len(bpy.data.objects) == count


@pytest.mark.parametrize("relative", ["dgs_corpus_sample/test/test_10_original.pose",
                                      "how2sign_openpose/clips/dev/json", "one json frame"])
def test_import_pose_file_and_openpose_folder(addon, shared_data, relative):
    if relative == "one json frame":  # picking one frame of a clip in the browser = the clip
        clips = shared_data / "how2sign_openpose/clips/dev/json"
        folder = sorted(p for p in clips.iterdir() if p.is_dir())[0]
        path, expected = sorted(folder.glob("*.json"))[0], folder
    else:
        path = shared_data / relative
        if path.is_dir():  # the clips folder holds one folder per clip
            path = sorted(p for p in path.iterdir() if p.is_dir())[0]
        expected = path
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.signgen.import_keypoints(filepath=str(path))
    stored = keypoints.stored_sequence(bpy.context.scene)
    assert stored.num_frames == load_keypoints(expected)[0].num_frames > 10


def test_retarget_bake_animates_default_character(addon, character, skels):
    scene = bpy.context.scene
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=1)
    before = {a.name for a in bpy.data.actions}
    rest = _world(character, "DEF-hand.R")
    bpy.ops.signgen.retarget_bake()
    action = character.animation_data.action
    assert action.name not in before and action.name == scene.signgen.last_action
    settings = scene.signgen
    assert settings.detected_preset.startswith("Rigify")
    # The deform hand (what the body mesh follows) moves through the take.
    positions = []
    for frame in range(scene.frame_start, scene.frame_end + 1, 10):
        scene.frame_set(frame)
        positions.append(_world(character, "DEF-hand.R"))
    positions = np.array(positions)
    assert np.linalg.norm(positions - rest, axis=1).max() > 0.1
    assert np.ptp(positions, axis=0).max() > 0.05
    # Frame range fits the 111-frame clip retimed to the scene's fps.
    fps = scene.render.fps / scene.render.fps_base
    assert scene.frame_end - scene.frame_start == int((111 - 1) * fps / 25 + 1e-6)
    # Violations: one row per KALS span, each on a real bone, clicking jumps there.
    assert len(settings.violations) > 0
    row = max(range(len(settings.violations)), key=lambda i: settings.violations[i].frame_start)
    item = settings.violations[row]
    assert item.bone in character.pose.bones
    assert scene.frame_start <= item.frame_start <= item.frame_end <= scene.frame_end + 1
    settings.violation_index = row
    assert scene.frame_current == item.frame_start
    pose_bone = character.pose.bones[item.bone]  # 5.0: PoseBone.select, 4.x: Bone.select
    assert pose_bone.select if hasattr(pose_bone, "select") else \
        character.data.bones[item.bone].select
    assert character.data.bones.active.name == item.bone
    bpy.ops.signgen.jump_to_violation(index=0)
    assert scene.frame_current == settings.violations[0].frame_start


def _user_action(rig) -> str:
    """The animator's own action on the rig (one key on the head bone)."""
    rig.pose.bones["head"].rotation_mode = 'XYZ'
    rig.pose.bones["head"].rotation_euler = (0.3, 0.0, 0.0)
    rig.keyframe_insert('pose.bones["head"].rotation_euler', frame=1)
    rig.animation_data.action.name = "my own action"
    return "my own action"


def test_sign_twice_keeps_both_takes_and_the_users_action(addon, character):
    settings = bpy.context.scene.signgen
    user = _user_action(character)
    settings.sign_language, settings.text = "sgg", "pizza essen"
    bpy.ops.signgen.sign()
    first = character.animation_data.action.name
    bpy.ops.signgen.sign()
    second = character.animation_data.action.name
    assert first != second and {first, second, user} <= {a.name for a in bpy.data.actions}
    tracks = [t for t in character.animation_data.nla_tracks]
    kept = {s.action.name for t in tracks for s in t.strips}
    assert {user, first} <= kept  # earlier actions parked on NLA tracks, intact
    action = bpy.data.actions[user]  # channelbags on 4.4+, the action's own curves before
    bags = [b for layer in getattr(action, "layers", ()) for s in layer.strips
            for b in s.channelbags]
    assert len(bags[0].fcurves if bags else action.fcurves) == 3
    assert bpy.data.actions[first].use_fake_user and bpy.data.actions[second].use_fake_user


def test_sign_as_nla_strip_puts_the_users_action_on_a_track_below(addon, character):
    settings = bpy.context.scene.signgen
    user = _user_action(character)
    settings.sign_language, settings.text, settings.output_mode = "sgg", "#ab", 'NLA'
    bpy.ops.signgen.sign()
    anim = character.animation_data
    assert anim.action is None  # an active action would evaluate on top of the take (issue 15)
    names = [t.name for t in anim.nla_tracks]
    take = [t for t in anim.nla_tracks if t.name.startswith("SignGen take")]
    assert len(take) == 1 and take[0].strips[0].action.name == settings.last_action
    assert not take[0].mute
    kept = anim.nla_tracks[names.index(f"SignGen kept: {user}")]
    assert kept.strips[0].action.name == user and not kept.mute
    assert names.index(kept.name) < names.index(take[0].name)


def test_undo_restores_the_scene_after_sign(addon, character):
    """Headless undo works when the operator is called with undo=True (bpy.ops' second
    positional argument): that is what the UI does for {'UNDO'} operators."""
    settings = bpy.context.scene.signgen
    settings.sign_language, settings.text = "sgg", "pizza"
    name = character.name
    bpy.ops.ed.undo_push(message="before sign")
    before = snapshot()
    bpy.ops.signgen.sign('EXEC_DEFAULT', True)
    assert snapshot() != before
    bpy.ops.ed.undo()
    assert snapshot() == before
    rig = bpy.data.objects[name]
    assert rig.animation_data is None or rig.animation_data.action is None


def test_export_bvh_glb_and_pose(addon, character, skels, tmp_path):
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=0)
    bpy.ops.signgen.retarget_bake()
    for fmt in ("BVH", "GLB", "POSE"):
        bpy.ops.signgen.export(filepath=str(tmp_path / "take"), export_format=fmt)
    bvh = (tmp_path / "take.bvh").read_text()
    assert bvh.startswith("HIERARCHY") and "hand_fk.L" in bvh
    frames = int(bvh.split("Frames:")[1].split()[0])
    assert frames == bpy.context.scene.frame_end - bpy.context.scene.frame_start + 1
    assert (tmp_path / "take.glb").read_bytes()[:4] == b"glTF"
    again = load_keypoints(tmp_path / "take.pose", normalise=False)[0]
    assert again.num_frames == load_keypoints(skels)[0].num_frames


def test_clear_highlights_removes_markers_and_rows(addon, character, skels):
    from signgen.app.blender.highlight import has_highlights
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=1)
    bpy.ops.signgen.retarget_bake()
    assert has_highlights(character) and bpy.context.scene.timeline_markers
    bpy.ops.signgen.clear_highlights()
    assert not has_highlights(character)
    assert len(bpy.context.scene.signgen.violations) == 0
    assert not bpy.context.scene.timeline_markers


def test_bake_onto_mpfb_rig_from_file(addon, shared_rigs, skels):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_mixamo.glb"))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    bpy.context.scene.signgen.target_rig = rig
    bpy.context.view_layer.objects.active = None
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=3, bake=True)
    assert bpy.context.scene.signgen.detected_preset == "Mixamo"
    scene = bpy.context.scene
    scene.frame_set(scene.frame_start)
    a = _world(rig, "mixamorig:RightHand")
    scene.frame_set(scene.frame_end)
    assert np.linalg.norm(_world(rig, "mixamorig:RightHand") - a) > 0.02


# ------------------------------------------------------------------ bad input changes nothing

def _linked_rig(tmp_path: Path, shared_rigs: Path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    name = next(o.name for o in bpy.data.objects if o.type == 'ARMATURE')
    library = tmp_path / "library.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(library), copy=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(str(library), link=True) as (_src, dst):
        dst.objects = [name]
    rig = dst.objects[0]
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    return rig


@pytest.mark.parametrize("case, operator, message", [
    ("no_armature", "sign", "Select your character's armature"),
    ("mesh", "retarget_bake", "is not an armature"),
    ("non_humanoid", "retarget_bake", "does not look like a humanoid rig"),
    ("edit_mode", "sign", "is in Edit mode"),
    ("linked", "retarget_bake", "linked from a library"),
    ("empty_text", "sign", "Type a sentence"),
    ("empty_text_block", "generate", "is empty"),
    ("nothing_to_bake", "retarget_bake", "Nothing to bake yet"),
])
def test_bad_input_reports_and_changes_nothing(addon, shared_rigs, skels, tmp_path, case,
                                               operator, message):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    settings = scene.signgen
    settings.text = "pizza"
    settings.sign_language = "sgg"
    if case == "linked":
        _linked_rig(tmp_path, shared_rigs)
        scene, settings = bpy.context.scene, bpy.context.scene.signgen
    if operator == "retarget_bake" and case != "nothing_to_bake":
        bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=0, preview=False)
    if case == "mesh":
        bpy.ops.mesh.primitive_cube_add()
    elif case == "non_humanoid":
        bpy.ops.object.armature_add()
    elif case == "edit_mode":
        bpy.ops.object.armature_add()
        bpy.ops.object.mode_set(mode='EDIT')
    elif case == "empty_text":
        settings.text = "   "
    elif case == "empty_text_block":
        settings.use_text_block = True
        settings.text_block = bpy.data.texts.new("sentence")
    elif case == "nothing_to_bake":
        bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    before = snapshot()
    with pytest.raises(RuntimeError, match=message):
        getattr(bpy.ops.signgen, operator)()
    assert snapshot() == before


def test_missing_and_corrupt_checkpoints_are_named(addon, tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(SignGenError, match="Checkpoint not found: .*nope.pt"):
        keypoints.generate_keypoints("hallo welt", checkpoint=str(missing))
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"this is not a checkpoint")
    # The loader's error must name the file.
    with pytest.raises(SignGenError, match="corrupt.pt"):
        keypoints.generate_keypoints("hallo welt", checkpoint=str(corrupt))


def test_generate_from_text_datablock_previews_the_planned_clip(addon):
    """Generate with the planner (fingerspelling needs no neural generator)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = bpy.context.scene.signgen
    text = bpy.data.texts.new("sentence")
    text.write("#abc\n")
    settings.use_text_block, settings.text_block, settings.sign_language = True, text, "gsg"
    bpy.ops.signgen.generate()
    stored = keypoints.stored_sequence(bpy.context.scene)
    expected, words = keypoints.generate_keypoints("#abc", sign_language="gsg")
    assert words == [("abc", "fingerspelled")]
    assert settings.plan_words == "abc [fingerspelled]"
    assert stored.num_frames == expected.num_frames > 30
    np.testing.assert_allclose(stored.joints, expected.joints, atol=1e-5)
    assert len([o for o in bpy.data.objects if o.name.startswith("SGN ")]) == 50


def test_the_spoken_language_setting_reaches_the_planner(addon):
    """DGS from an English sentence: '12' is fingerspelled T-W-E-L-V-E, not Z-W-Ö-L-F."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = bpy.context.scene.signgen
    settings.use_text_block, settings.text, settings.sign_language = False, "12", "gsg"
    frames = {}
    for spoken in ("de", "en"):
        settings.spoken_language = spoken
        assert bpy.ops.signgen.generate() == {'FINISHED'}
        stored = keypoints.stored_sequence(bpy.context.scene)
        expected, _ = keypoints.generate_keypoints("12", sign_language="gsg",
                                                   spoken_language=spoken)
        letters = [l["letter"].lower() for l in expected.meta["plan"][0]["letters"]]
        assert letters == list({"de": "zwölf", "en": "twelve"}[spoken])
        np.testing.assert_allclose(stored.joints, expected.joints, atol=1e-5)
        frames[spoken] = stored.num_frames
    assert frames["en"] != frames["de"]  # two different takes (146 and 139 frames)


def test_set_scene_fps_mode_and_start_frame(addon, character, skels):
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    settings = scene.signgen
    settings.fps_mode, settings.start_frame = 'SET', 101
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=1)
    bpy.ops.signgen.retarget_bake()
    assert scene.render.fps == 25
    assert (scene.frame_start, scene.frame_end) == (101, 101 + 110)
    assert all(101 <= v.frame_start <= 211 for v in settings.violations)


def test_preset_override_is_used_and_a_wrong_one_is_refused(addon, shared_rigs, skels):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_mixamo.glb"))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    bpy.context.view_layer.objects.active = rig
    settings = bpy.context.scene.signgen
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=0, preview=False)
    settings.preset = "Mixamo"
    bpy.ops.signgen.retarget_bake()
    assert "override" in settings.detection_message
    settings.preset = "OpenPose body"
    before = snapshot()
    with pytest.raises(RuntimeError, match="no arm or hand bones"):
        bpy.ops.signgen.retarget_bake()
    assert snapshot() == before


@pytest.mark.parametrize("rig_file, preset, note", [
    ("mpfb_game_engine_tpose.glb", "Unreal", "fingers 3/3/3/3/3"),
    ("mpfb_openpose.glb", "OpenPose body", "No finger bones"),
    ("webxr_generic_hand_left.glb", "WebXR hand (left)", "No arm bones"),
])
def test_detect_rig_shows_the_preset_and_what_is_missing(addon, shared_rigs, rig_file, preset,
                                                         note):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / rig_file))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    mesh = next((o for o in bpy.data.objects if o.type == 'MESH' and any(
        m.type == 'ARMATURE' and m.object == rig for m in o.modifiers)), None)
    # A selected mesh skinned to the rig is as good as the rig itself.
    bpy.context.view_layer.objects.active = mesh or rig
    bpy.ops.signgen.detect_rig()
    settings = bpy.context.scene.signgen
    assert settings.detected_preset.startswith(preset)
    assert note in settings.detection_message or note in pipeline.match_rig(rig).message


_BUNDLED = Path(__file__).resolve().parents[1] / "model" / "assets" / "bundled.pt"


@pytest.mark.skipif(not (_BUNDLED.is_file() or _BUNDLED.with_suffix(".onnx").is_file()),
                    reason="the bundled generator (model/assets/bundled.*) is not built yet")
def test_generate_and_sign_free_text_with_the_bundled_generator(addon, character):
    settings = bpy.context.scene.signgen
    settings.sign_language, settings.text = "gsg", "am montag regnet es im norden"
    bpy.ops.signgen.generate()
    stored = keypoints.stored_sequence(bpy.context.scene)
    assert stored.num_frames > 10 and "[generated]" in settings.plan_words
    bpy.ops.signgen.sign()
    assert character.animation_data.action.name == settings.last_action
    scene = bpy.context.scene
    scene.frame_set(scene.frame_start)
    a = _world(character, "DEF-hand.R")
    moved = []
    for frame in range(scene.frame_start, scene.frame_end + 1, 5):
        scene.frame_set(frame)
        moved.append(np.linalg.norm(_world(character, "DEF-hand.R") - a))
    assert max(moved) > 0.02


def test_picking_a_target_rig_shows_its_preset(addon, shared_rigs):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_mixamo.glb"))
    settings = bpy.context.scene.signgen
    settings.target_rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    assert settings.detected_preset == "Mixamo" and "score" in settings.detection_message
    bpy.ops.object.armature_add()
    settings.target_rig = bpy.context.active_object  # one bone: not a humanoid
    assert settings.detected_preset == ""
    assert "does not look like a humanoid" in settings.detection_message


def test_default_character_take_is_checked_on_both_kals_layers(addon, character, skels):
    """Retarget & Bake checks the clip as given and the baked Rigify rig: every row names its
    layer, the rig layer (bones of fixed length) has no bone-length row, and every marker
    carries its layer."""
    scene = bpy.context.scene
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=1)
    bpy.ops.signgen.retarget_bake()
    rows = list(scene.signgen.violations)
    assert {r.layer for r in rows} == {"source", "rig"}
    assert [r for r in rows if r.layer == "source" and r.rule == "bone_length"]
    assert not [r for r in rows if r.layer == "rig" and r.rule == "bone_length"]
    markers = [(m.name, m.frame) for m in scene.timeline_markers if m.name.startswith("KALS ")]
    # one marker per raw KALS span; every merged row starts on one of its spans' markers
    assert len(markers) >= len(rows)
    assert all(m.split()[1] in ("source", "rig") for m, _ in markers)
    for r in rows:
        assert any(name.startswith(f"KALS {r.layer} {r.rule} ") and frame == r.frame_start
                   for name, frame in markers), (r.layer, r.rule, r.label, r.frame_start)
    assert 0 <= scene.signgen.last_kvr <= min(scene.signgen.last_kvr_source,
                                              scene.signgen.last_kvr_rig) <= 1


def test_export_glb_of_an_nla_take(addon, character, skels, tmp_path):
    """A take baked as an NLA strip (no active action) still exports: the glTF holds the take's
    animation, and the rig is left without an active action as before."""
    import json
    import struct
    settings = bpy.context.scene.signgen
    settings.output_mode = 'NLA'
    bpy.ops.signgen.import_keypoints(filepath=str(skels), clip_index=1)
    bpy.ops.signgen.retarget_bake()
    assert character.animation_data.action is None
    bpy.ops.signgen.export(filepath=str(tmp_path / "take"), export_format='GLB')
    data = (tmp_path / "take.glb").read_bytes()
    length, kind = struct.unpack_from("<II", data, 12)
    assert data[:4] == b"glTF" and kind == 0x4E4F534A  # first chunk: JSON
    gltf = json.loads(data[20:20 + length])
    channels = max((len(a["channels"]) for a in gltf.get("animations", [])), default=0)
    assert channels > 40, channels  # arms, hands and fingers of the take
    assert character.animation_data.action is None


@pytest.mark.skipif(not (_BUNDLED.is_file() or _BUNDLED.with_suffix(".onnx").is_file()),
                    reason="the bundled generator (model/assets/bundled.*) is not built yet")
@pytest.mark.parametrize("fps", [24, 30])
def test_retimed_sign_adds_no_rig_only_wrist_violation(addon, shared_rigs, fps):
    """Sign on a scene at another rate than the clip's 25 fps (Blender's default is 24): the
    baked rig must not bend a wrist past the KALS limit where the source does not. This take
    did, 23-47 deg, while the forearm's twist flipped where it lay along the palm's radial
    axis and the retiming slerped forearm and hand apart through the flip."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_mixamo.glb"))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    bpy.context.scene.render.fps = fps
    settings = bpy.context.scene.signgen
    settings.target_rig = rig
    bpy.context.view_layer.objects.active = rig
    settings.sign_language, settings.text = "gsg", "am montag regnet es im norden"
    assert bpy.ops.signgen.sign() == {'FINISHED'}
    assert settings.fps_mode == 'KEEP' and rig.animation_data.action.name == settings.last_action
    wrist = [(v.layer, v.frame_start, v.frame_end, v.peak) for v in settings.violations
             if v.rule == "joint_angle" and "wrist" in v.detail]
    source = {t for layer, a, b, _ in wrist if layer == "source" for t in range(a, b + 1)}
    rig_only = [w for w in wrist if w[0] == "rig" and not set(range(w[1], w[2] + 1)) <= source]
    assert not rig_only, rig_only
