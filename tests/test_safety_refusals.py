"""Issue 15: every refused SignGen operator leaves the scene exactly as it was. One scene with
real state (the MPFB game-engine rig, the user's own action, a baked take with its KALS
highlights and markers, a stored clip), then each bad input on each operator: the operator must
refuse with a clear message and `scene_snapshot` must find nothing changed."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import pytest

bpy = pytest.importorskip("bpy")

from scene_snapshot import assert_unchanged, snapshot  # noqa: E402

pytestmark = pytest.mark.bpy


@pytest.fixture(scope="module")
def busy_scene(addon, shared_rigs, shared_data, tmp_path_factory) -> Path:
    """A scene an animator has worked in; saved once, reopened for every case."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 25
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    bpy.context.view_layer.objects.active = rig
    rig.pose.bones["head"].rotation_mode = 'QUATERNION'
    rig.pose.bones["head"].rotation_quaternion = (0.9, 0.3, 0.0, 0.0)
    rig.keyframe_insert('pose.bones["head"].rotation_quaternion', frame=1)
    rig.animation_data.action.name = "my own action"
    bpy.context.scene.timeline_markers.new("my marker", frame=7)
    clip = shared_data / "phoenix14t_pt50" / "dev.skels"
    assert bpy.ops.signgen.import_keypoints(filepath=str(clip), clip_index=1,
                                            preview=True) == {'FINISHED'}
    assert bpy.ops.signgen.retarget_bake() == {'FINISHED'}
    bpy.context.scene.frame_set(12)
    path = tmp_path_factory.mktemp("busy") / "busy.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def _rig() -> Any:
    return next(o for o in bpy.data.objects if o.type == 'ARMATURE' and "rig" in o.name.lower())


def _one_bone_rig(target: bool = True) -> Any:
    bpy.ops.object.armature_add()
    obj = bpy.context.active_object
    if target:
        bpy.context.scene.signgen.target_rig = obj
    return obj


def _edit_mode() -> None:
    bpy.context.view_layer.objects.active = _rig()
    bpy.ops.object.mode_set(mode='EDIT')


def _tweak_mode() -> None:
    anim = _rig().animation_data
    track = next(t for t in anim.nla_tracks if t.name.startswith("SignGen kept"))
    track.strips[0].select = True
    anim.use_tweak_mode = True
    assert anim.use_tweak_mode


def _mesh_without_rig() -> None:
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.scene.signgen.target_rig = None


def _damage_stored_clip() -> None:
    data = bpy.context.scene["signgen_keypoints"]
    data["frames"] = int(data["frames"]) + 7  # joints no longer fit the frame count


def _text(value: str) -> Callable[[], None]:
    def setup() -> None:
        settings = bpy.context.scene.signgen
        settings.sign_language, settings.text = "sgg", value
    return setup


def _text_block(content: str | None) -> Callable[[], None]:
    def setup() -> None:
        settings = bpy.context.scene.signgen
        settings.use_text_block = True
        if content is not None:
            block = bpy.data.texts.new("sentence")
            block.write(content)
            settings.text_block = block
    return setup


def _setting(name: str, value: Any) -> Callable[[], None]:
    return lambda: setattr(bpy.context.scene.signgen, name, value)


def _no_stored_clip() -> None:
    del bpy.context.scene["signgen_keypoints"]


def _file(tmp: Path, name: str, data: bytes) -> str:
    path = tmp / name
    path.write_bytes(data)
    return str(path)


# operator, keyword arguments (a function of tmp_path and the shared data), setup, message
CASES = {
    "sign-empty-text": ("sign", {}, _text("   "), "Type a sentence"),
    "sign-no-text-block": ("sign", {}, _text_block(None), "Pick a Text datablock"),
    "sign-edit-mode": ("sign", {}, lambda: (_text("pizza")(), _edit_mode()), "is in Edit mode"),
    "sign-tweak-mode": ("sign", {}, lambda: (_text("pizza")(), _tweak_mode()), "tweak mode"),
    "sign-mesh-without-rig": ("sign", {}, lambda: (_text("pizza")(), _mesh_without_rig()),
                              "not an armature"),
    "sign-non-humanoid": ("sign", {}, lambda: (_text("pizza")(), _one_bone_rig()),
                          "does not look like a humanoid rig"),
    "sign-wrong-preset": ("sign", {}, lambda: (_text("pizza")(),
                                               _setting("preset", "OpenPose body")()),
                          "no arm or hand bones"),
    "sign-nothing-to-sign": ("sign", {}, _text("#\u2603"), "nothing to sign in"),
    "generate-empty-text-block": ("generate", {}, _text_block(""), "is empty"),
    "import-missing-file": ("import_keypoints", lambda tmp, data: {
        "filepath": str(tmp / "none.pose")}, None, "Keypoint file not found"),
    "import-corrupt-pose": ("import_keypoints", lambda tmp, data: {
        "filepath": _file(tmp, "broken.pose", b"\x00not a pose file")}, None, "broken.pose"),
    "import-corrupt-npz": ("import_keypoints", lambda tmp, data: {
        "filepath": _file(tmp, "broken.npz", b"PK\x03\x04 nonsense")}, None, "broken.npz"),
    "import-clip-out-of-range": ("import_keypoints", lambda tmp, data: {
        "filepath": str(data / "phoenix14t_pt50" / "dev.skels"), "clip_index": 9}, None,
        "holds 5 clips; clip 9 does not exist"),
    "import-empty-folder": ("import_keypoints", lambda tmp, data: {
        "filepath": "", "directory": str(tmp)}, None, "a folder without OpenPose .json"),
    "import-bake-non-humanoid": ("import_keypoints", lambda tmp, data: {
        "filepath": str(data / "phoenix14t_pt50" / "dev.skels"), "clip_index": 0,
        "bake": True}, _one_bone_rig, "does not look like a humanoid rig"),
    "import-bake-mesh-without-rig": ("import_keypoints", lambda tmp, data: {
        "filepath": str(data / "phoenix14t_pt50" / "dev.skels"), "bake": True},
        _mesh_without_rig, "not an armature"),
    "export-no-path": ("export", {"export_format": 'BVH'}, None, "No file to export to"),
    "export-rig-without-take": ("export", lambda tmp, data: {
        "filepath": str(tmp / "x.bvh"), "export_format": 'BVH'}, _one_bone_rig,
        "has no active take to export"),
    "export-pose-without-clip": ("export", lambda tmp, data: {
        "filepath": str(tmp / "x.pose"), "export_format": 'POSE'}, _no_stored_clip,
        "No keypoints to export"),
    "export-into-a-file": ("export", lambda tmp, data: {
        "filepath": str(Path(_file(tmp, "a_file", b"x")) / "take.bvh"),
        "export_format": 'BVH'}, None, "Cannot export to"),
    "retarget-nothing-stored": ("retarget_bake", {}, _no_stored_clip, "Nothing to bake yet"),
    "retarget-damaged-clip": ("retarget_bake", {}, _damage_stored_clip,
                              "The stored keypoint clip is damaged"),
    "retarget-non-humanoid": ("retarget_bake", {}, _one_bone_rig,
                              "does not look like a humanoid rig"),
    "retarget-edit-mode": ("retarget_bake", {}, _edit_mode, "is in Edit mode"),
    "retarget-tweak-mode": ("retarget_bake", {}, _tweak_mode, "tweak mode"),
    "detect-non-humanoid": ("detect_rig", {}, _one_bone_rig, "does not look like a humanoid"),
    "jump-no-such-violation": ("jump_to_violation", {"index": 9999}, None,
                               "No violation number 9999"),
    "character-edit-mode": ("add_default_character", {}, _edit_mode, "Object mode"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_refused_operator_changes_nothing(busy_scene, shared_data, tmp_path, case):
    operator, kwargs, setup, message = CASES[case]
    bpy.ops.wm.open_mainfile(filepath=str(busy_scene), load_ui=False)
    bpy.context.view_layer.objects.active = _rig()
    if setup is not None:
        setup()
    if callable(kwargs):
        kwargs = kwargs(tmp_path, shared_data)
    before = snapshot()
    with pytest.raises(RuntimeError) as info:
        getattr(bpy.ops.signgen, operator)(**kwargs)
    assert message in str(info.value), str(info.value)
    assert "Traceback" not in str(info.value)
    assert_unchanged(before)


def _first_key(action_name: str) -> Any:
    from signgen.app.blender import actions as act
    return act.action_fcurves(bpy.data.actions[action_name])[0].keyframe_points[0]


MUTATIONS = {
    "a key value": lambda: setattr(_first_key("my own action"), "co",
                                   (_first_key("my own action").co[0],
                                    _first_key("my own action").co[1] + 1e-6)),
    "an NLA track's mute": lambda: setattr(_rig().animation_data.nla_tracks[0], "mute",
                                           not _rig().animation_data.nla_tracks[0].mute),
    "a marker": lambda: setattr(bpy.context.scene.timeline_markers[0], "frame", 99),
    "the stored clip": lambda: bpy.context.scene["signgen_keypoints"].update({"fps": 24.0}),
    "an object matrix": lambda: setattr(_rig(), "location", (0.0, 0.0, 1e-6)),
    "a pose bone": lambda: setattr(_rig().pose.bones["hand_l"], "location", (0.0, 1e-6, 0.0)),
    "the scene fps": lambda: setattr(bpy.context.scene.render, "fps", 30),
    "a new action": lambda: bpy.data.actions.new("stray"),
}


@pytest.mark.parametrize("what", list(MUTATIONS))
def test_the_snapshot_sees_each_kind_of_change(busy_scene, what):
    bpy.ops.wm.open_mainfile(filepath=str(busy_scene), load_ui=False)
    before = snapshot()
    MUTATIONS[what]()
    bpy.context.view_layer.update()
    with pytest.raises(AssertionError, match="the scene changed"):
        assert_unchanged(before)
