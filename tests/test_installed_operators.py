"""Every `bpy.ops.signgen.*` operator, driven as a user would with the extension INSTALLED from
the built zip (no wheels: onnxruntime and pose-format come from the .venv this runs in).

A subprocess (fresh Blender, its own BLENDER_USER_RESOURCES, no conftest) installs the zip into
the user extensions repository, enables it, checks that the operators come from the installed
`bl_ext.user_default.signgen` package (the repository's copy is never imported there), drives
each operator on a factory-startup scene with real rigs from ../shared/rigs and the generated
Rigify human, tries one bad input per operator family, re-imports the BVH/GLB exports with
Blender's importers, then disables and uninstalls the extension. The .pose/.npz exports are read
back here with the repository's `core.io.load_keypoints`.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from signgen.core.io import load_keypoints

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

_SCRIPT = textwrap.dedent('''
    import json, os, sys
    import bpy
    import addon_utils

    zip_path, rigs, data, out_dir, result_path = sys.argv[-5:]
    out = {"repo_signgen_imported_before": "signgen" in sys.modules}
    NAME = "bl_ext.user_default.signgen"
    scene = lambda: bpy.context.scene

    def run(op, **kw):
        """Call an operator; '' when it finished, else Blender's error text."""
        try:
            result = op(**kw)
        except RuntimeError as exc:
            return str(exc) or "error"
        return "" if result == {"FINISHED"} else f"result {sorted(result)}"

    def keyed(action):
        """Number of keyframes of an action (5.0 channelbags, 4.2 action.fcurves)."""
        if action is None:
            return 0
        curves = []
        for layer in getattr(action, "layers", ()):
            for strip in layer.strips:
                for bag in strip.channelbags:
                    curves += list(bag.fcurves)
        if not curves and hasattr(action, "fcurves"):
            curves = list(action.fcurves)
        return sum(len(c.keyframe_points) for c in curves)

    def take(obj, known):
        """[name, existed before, keys] of the rig's active action ('' when it has none)."""
        action = obj.animation_data.action if obj.animation_data else None
        if action is None:
            return ["", False, 0]
        return [action.name, action.name in known, keyed(action)]

    def selected(rig, name):
        """5.0+: PoseBone.select (5.3 has no Bone.select), 4.x: Bone.select."""
        pose_bone = rig.pose.bones[name]
        return pose_bone.select if hasattr(pose_bone, "select") else rig.data.bones[name].select

    def actions():
        return sorted(a.name for a in bpy.data.actions)

    def make_active(obj):
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        obj.select_set(True)
        bpy.context.view_layer.objects.active = obj

    def import_rig(path):
        known = set(bpy.data.objects)
        bpy.ops.import_scene.gltf(filepath=path)
        rig = next(o for o in bpy.data.objects if o not in known and o.type == "ARMATURE")
        make_active(rig)
        return rig

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                             enable_on_install=True)
    out["enabled"] = NAME in bpy.context.preferences.addons
    module = sys.modules[NAME]
    out["module_file"] = module.__file__
    out["op_module"] = bpy.types.SIGNGEN_OT_sign.__module__
    out["repo_signgen_imported"] = "signgen" in sys.modules
    pipeline = sys.modules[NAME + ".app.take"]
    keypoints = sys.modules[NAME + ".app.keypoints"]
    highlight = sys.modules[NAME + ".app.blender.highlight"]
    # The installed package bundles its own core: the clips it stores are its own classes.
    out["pipeline_file"] = pipeline.__file__

    # ---- bad input, one per operator family: an error, nothing changed
    bad = {}
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    settings = scene().signgen
    before = (settings.detected_preset, actions(), len(bpy.data.objects))
    bad["detect_mesh_only"] = run(bpy.ops.signgen.detect_rig)
    settings.text, settings.sign_language = "pizza essen", "sgg"
    bad["sign_mesh_only"] = run(bpy.ops.signgen.sign)
    bad["retarget_nothing"] = run(bpy.ops.signgen.retarget_bake)
    settings.text = "   "
    bad["generate_empty"] = run(bpy.ops.signgen.generate)
    missing = os.path.join(out_dir, "no_such_clip.pose")
    bad["import_missing"] = run(bpy.ops.signgen.import_keypoints, filepath=missing)
    bad["export_nothing"] = run(bpy.ops.signgen.export,
                                filepath=os.path.join(out_dir, "nothing.pose"),
                                export_format="POSE")
    bad["jump_empty"] = run(bpy.ops.signgen.jump_to_violation, index=3)
    bad["unchanged"] = before == (settings.detected_preset, actions(), len(bpy.data.objects))
    bad["nothing_stored"] = keypoints.stored_sequence(scene()) is None
    bad["no_export_file"] = not os.path.exists(os.path.join(out_dir, "nothing.pose"))
    bad["no_preview"] = "SignGen Preview" not in bpy.data.collections
    bpy.data.objects.remove(cube)
    out["bad"] = bad

    # ---- the generated Rigify human: add, detect, generate, retarget & bake
    r = {}
    count = len(bpy.data.objects)
    r["add"] = run(bpy.ops.signgen.add_default_character)
    human = settings.target_rig
    # bad input for the bake family on a real armature: nothing generated or imported yet
    r["retarget_nothing"] = run(bpy.ops.signgen.retarget_bake)
    r["export_no_take"] = run(bpy.ops.signgen.export,
                              filepath=os.path.join(out_dir, "no_take.bvh"),
                              export_format="BVH")
    r["no_take_files"] = [f for f in os.listdir(out_dir) if f.startswith("no_take")]
    r["human"] = [human.type, len(human.data.bones), len(bpy.data.objects) - count,
                  any(o.type == "MESH" and o.parent == human for o in bpy.data.objects)]
    r["detect"] = run(bpy.ops.signgen.detect_rig)
    r["detected"] = settings.detected_preset
    settings.text = "pizza essen"
    r["generate"] = run(bpy.ops.signgen.generate)
    preview = bpy.data.collections.get("SignGen Preview")
    joints = [] if preview is None else [o for o in preview.all_objects
                                         if o.type == "EMPTY" and o.name.startswith("SGN ")]
    r["preview_empties"] = len(joints)
    r["preview_keys"] = min((keyed(o.animation_data.action) if o.animation_data else 0
                             for o in joints), default=0)
    stored = keypoints.stored_sequence(scene())
    r["generated_frames"] = 0 if stored is None else stored.num_frames
    r["plan_words"] = settings.plan_words
    # the zip has no wheels: the bundled model runs on the .venv's onnxruntime
    r["generators"] = [[gen.info["backend"], gen.info["checkpoint"]]
                       for gen in keypoints._GENERATORS.values()]
    r["onnxruntime_file"] = getattr(sys.modules.get("onnxruntime"), "__file__", "")
    r["human_take_after_generate"] = take(human, set())[0]  # generate bakes nothing
    known = set(actions())
    r["retarget"] = run(bpy.ops.signgen.retarget_bake)
    r["take"] = take(human, known) + [settings.last_action]
    out["rigify"] = r

    # ---- a real rig from ../shared/rigs: sign, import (.skels/.pose/OpenPose), export, jump, clear
    g = {}
    settings.target_rig = None  # target = the active armature
    rig = import_rig(os.path.join(rigs, "mpfb_game_engine.glb"))
    known = set(actions())
    g["sign"] = run(bpy.ops.signgen.sign)
    g["sign_take"] = take(rig, known) + [settings.detected_preset]
    known = set(actions())
    g["skels"] = run(bpy.ops.signgen.import_keypoints,
                     filepath=os.path.join(data, "phoenix14t_pt50", "dev.skels"),
                     clip_index=1, bake=True)
    g["skels_take"] = take(rig, known) + [keypoints.stored_sequence(scene()).num_frames]
    g["violations"] = len(settings.violations)
    g["markers"] = len(scene().timeline_markers)
    g["highlighted"] = highlight.has_highlights(rig)
    # jump_to_violation: the row with the latest start, so the frame must move there
    rows = settings.violations
    row = max(range(len(rows)), key=lambda i: rows[i].frame_start)
    scene().frame_set(scene().frame_start)
    for bone in rig.pose.bones:
        # 5.0: PoseBone.select, 4.x: Bone.select; the bone must be selected by the jump
        (bone if hasattr(bone, "select") else bone.bone).select = False
    g["jump"] = run(bpy.ops.signgen.jump_to_violation, index=row)
    item = rows[row]
    g["jump_state"] = [scene().frame_current, item.frame_start, item.bone,
                       item.bone in rig.pose.bones and selected(rig, item.bone),
                       rig.data.bones.active.name if rig.data.bones.active else ""]
    # export the take on this rig, and the stored keypoints
    for fmt, ext in (("BVH", "bvh"), ("GLB", "glb"), ("POSE", "pose"), ("NPZ", "npz")):
        g["export_" + fmt] = run(bpy.ops.signgen.export,
                                 filepath=os.path.join(out_dir, "take." + ext),
                                 export_format=fmt)
    g["export_frames"] = [scene().frame_start, scene().frame_end]
    marks = lambda: [(m.name, m.frame) for m in scene().timeline_markers]
    recorded = [tuple(m) for m in json.loads(rig[highlight.RECORD_KEY])["markers"]]
    g["recorded_markers"] = [len(recorded), set(recorded) <= set(marks())]
    count = len(marks())
    g["clear"] = run(bpy.ops.signgen.clear_highlights)
    # The last take's rig (rows) and the target are cleared; the human's older take is not
    # (its markers may share names and frames with this rig's, so count them).
    g["after_clear"] = [len(settings.violations), count - len(marks()) - len(recorded),
                        highlight.has_highlights(rig), highlight.has_highlights(human)]
    settings.target_rig = human  # clearing with the human as target clears its take too
    g["clear_human"] = run(bpy.ops.signgen.clear_highlights)
    g["after_clear_human"] = [highlight.has_highlights(human),
                              [n for n, _f in marks() if n.startswith("KALS")]]
    settings.target_rig = None
    # .pose (preview only) and an OpenPose folder (baked onto the rig)
    pose = os.path.join(data, "dgs_corpus_sample", "test", "test_10_original.pose")
    g["pose"] = run(bpy.ops.signgen.import_keypoints, filepath=pose)
    g["pose_frames"] = keypoints.stored_sequence(scene()).num_frames
    g["pose_label"] = settings.keypoints_label
    g["pose_format_file"] = getattr(sys.modules.get("pose_format"), "__file__", "")
    clips = os.path.join(data, "how2sign_openpose", "clips", "dev", "json")
    folder = sorted(os.path.join(clips, d) for d in os.listdir(clips)
                    if os.path.isdir(os.path.join(clips, d)))[0]
    g["openpose"] = run(bpy.ops.signgen.import_keypoints, filepath=folder)
    g["openpose_frames"] = keypoints.stored_sequence(scene()).num_frames
    # Baking that clip onto the rig (known to fail today: NaN finger rotations)
    known, objects = set(actions()), len(bpy.data.objects)
    g["openpose_bake"] = run(bpy.ops.signgen.import_keypoints, filepath=folder, bake=True)
    g["openpose_take"] = take(rig, known)
    g["openpose_bake_failed_cleanly"] = bool(g["openpose_bake"]) and (
        set(actions()) == known and len(bpy.data.objects) == objects)
    g["openpose_folder"] = folder
    # bad input for the import family on a real file: a .skels clip that does not exist
    known = set(actions())
    g["skels_bad_clip"] = run(bpy.ops.signgen.import_keypoints,
                              filepath=os.path.join(data, "phoenix14t_pt50", "dev.skels"),
                              clip_index=100000, bake=True)
    g["bad_clip_unchanged"] = [set(actions()) == known,
                               keypoints.stored_sequence(scene()).num_frames]
    out["game_engine"] = g

    # ---- disable and uninstall, as a user would
    addon_utils.disable(NAME, default_set=True)
    out["left_after_disable"] = [n for n in dir(bpy.types) if "SIGNGEN" in n.upper()]
    out["scene_prop_after_disable"] = hasattr(bpy.types.Scene, "signgen")
    repos = bpy.context.preferences.extensions.repos
    index = next(i for i, repo in enumerate(repos) if repo.module == "user_default")
    out["uninstall"] = run(bpy.ops.extensions.package_uninstall, repo_index=index,
                           pkg_id="signgen")
    out["enabled_after"] = NAME in bpy.context.preferences.addons
    out["installed_after"] = os.path.exists(os.path.dirname(out["module_file"]))

    # ---- the BVH/GLB exports parse back with Blender's own importers, with animation
    back = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=os.path.join(out_dir, "take.bvh"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    act = arm.animation_data.action if arm.animation_data else None
    back["bvh"] = [len(arm.data.bones), keyed(act),
                   None if act is None else list(act.frame_range)]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=os.path.join(out_dir, "take.glb"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    back["glb"] = [len(arm.data.bones), max((keyed(a) for a in bpy.data.actions), default=0),
                   any(o.type == "MESH" for o in bpy.data.objects)]
    out["reimport"] = back
    open(result_path, "w").write(json.dumps(out))
    if not bpy.app.binary_path and tuple(bpy.app.version) < (5, 0, 0):
        os._exit(0)  # bpy 4.x module: crash/hang at exit with Rigify's panels (signgen_batch)
''')


@pytest.fixture(scope="module")
def installed_run(built_zip_for_ops, shared_rigs, shared_data, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("installed_ops")
    script, result, out_dir = tmp / "user.py", tmp / "result.json", tmp / "exports"
    out_dir.mkdir()
    script.write_text(_SCRIPT, encoding="utf-8")
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp / "user"))
    env.pop("PYTHONPATH", None)  # nothing may put the repository's package on the path
    proc = subprocess.run(
        [sys.executable, str(script), str(built_zip_for_ops), str(shared_rigs),
         str(shared_data), str(out_dir), str(result)],
        cwd=tmp, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(result.read_text()), out_dir, tmp / "user", proc.stderr


@pytest.fixture(scope="module")
def built_zip_for_ops(tmp_path_factory) -> Path:
    from file_modules import load_script
    builder = load_script("build_extension.py", "build_extension")
    tmp = tmp_path_factory.mktemp("ops_dist")
    (zip_path,) = builder.build(tmp / "dist", build_dir=tmp / "build")  # no wheels
    return zip_path


def test_operators_come_from_the_installed_extension(installed_run):
    out, _exports, user, _log = installed_run
    assert out["enabled"]
    assert not out["repo_signgen_imported_before"] and not out["repo_signgen_imported"]
    installed = user / "extensions" / "user_default" / "signgen"
    assert Path(out["module_file"]) == installed / "__init__.py"
    assert Path(out["pipeline_file"]) == installed / "app" / "take.py"
    assert out["op_module"].startswith("bl_ext.user_default.signgen.")


def test_bad_input_reports_an_error_and_changes_nothing(installed_run):
    bad = installed_run[0]["bad"]
    assert "not an armature" in bad["detect_mesh_only"]
    assert "not an armature" in bad["sign_mesh_only"]
    assert "not an armature" in bad["retarget_nothing"] or "Nothing to bake" in \
        bad["retarget_nothing"]
    assert "Type a sentence" in bad["generate_empty"]
    assert "no_such_clip.pose" in bad["import_missing"]
    assert "No keypoints to export" in bad["export_nothing"]
    assert "No violation number 3" in bad["jump_empty"]
    assert bad["unchanged"] and bad["nothing_stored"] and bad["no_export_file"]
    assert bad["no_preview"]


def test_rigify_human_add_detect_generate_bake(installed_run):
    r = installed_run[0]["rigify"]
    assert r["add"] == "" and r["human"][0] == "ARMATURE" and r["human"][1] > 100
    assert r["human"][2] >= 2 and r["human"][3]  # the rig and a body skinned to it
    assert "Nothing to bake yet" in r["retarget_nothing"]
    assert "has no active take to export" in r["export_no_take"] and r["no_take_files"] == []
    assert r["detect"] == "" and r["detected"].startswith("Rigify")
    assert r["generate"] == "" and r["preview_empties"] == 50 and r["generated_frames"] > 10
    assert r["preview_keys"] >= r["generated_frames"]  # every joint empty is animated
    assert "pizza" in r["plan_words"] and r["human_take_after_generate"] == ""
    installed = installed_run[2] / "extensions" / "user_default" / "signgen"
    if (ROOT / "model" / "assets" / "bundled.onnx").is_file():  # shipped: Auto picks ONNX
        onnx = installed / "model" / "assets" / "bundled.onnx"
        assert r["generators"] == [["onnx", str(onnx)]]
        assert Path(r["onnxruntime_file"]).is_relative_to(sys.prefix)  # from the .venv
    assert r["retarget"] == ""
    name, existed, keys, last = r["take"]
    assert name.startswith("SignGen") and not existed and last == name and keys > 100


def test_real_rig_sign_import_jump_clear(installed_run, shared_data):
    g = installed_run[0]["game_engine"]
    assert g["sign"] == "" and g["sign_take"][0].startswith("SignGen")
    assert not g["sign_take"][1] and g["sign_take"][2] > 100
    assert g["sign_take"][3].startswith("Unreal")
    skels = shared_data / "phoenix14t_pt50" / "dev.skels"
    assert g["skels"] == "" and not g["skels_take"][1] and g["skels_take"][2] > 100
    assert g["skels_take"][3] == load_keypoints(skels)[1].num_frames
    assert g["violations"] > 0 and g["markers"] > 0 and g["highlighted"]
    frame, start, bone, selected, active = g["jump_state"]
    assert g["jump"] == "" and frame == start and selected and active == bone
    assert g["recorded_markers"][0] > 0 and g["recorded_markers"][1]
    assert g["clear"] == "" and g["after_clear"] == [0, 0, False, True]
    assert g["clear_human"] == "" and g["after_clear_human"] == [False, []]
    pose = shared_data / "dgs_corpus_sample" / "test" / "test_10_original.pose"
    assert g["pose"] == "" and g["pose_frames"] == load_keypoints(pose)[0].num_frames > 10
    assert g["pose_label"].startswith("test_10_original.pose")
    assert Path(g["pose_format_file"]).is_relative_to(sys.prefix)  # no wheels in the zip
    openpose = load_keypoints(Path(g["openpose_folder"]))[0].num_frames
    assert g["openpose"] == "" and g["openpose_frames"] == openpose > 10
    assert "dev.skels" in g["skels_bad_clip"] and g["bad_clip_unchanged"] == [True, openpose]


def test_openpose_folder_bakes_onto_the_real_rig(installed_run):
    """2-D How2Sign footage has coincident keypoints (zero-length bones): they are treated as
    missing, never turned into singular rotations."""
    g = installed_run[0]["game_engine"]
    assert g["openpose_bake"] == "", g["openpose_bake"]
    assert g["openpose_take"][0].startswith("SignGen") and g["openpose_take"][2] > 100


def test_exports_parse_back(installed_run, shared_data):
    out, exports, _user, _log = installed_run
    g = out["game_engine"]
    for fmt in ("BVH", "GLB", "POSE", "NPZ"):
        assert g["export_" + fmt] == "", fmt
    frames = g["export_frames"][1] - g["export_frames"][0] + 1
    bones, keys, frame_range = out["reimport"]["bvh"]
    assert bones > 40 and keys > frames and frame_range[1] - frame_range[0] >= frames - 2
    bones, keys, has_mesh = out["reimport"]["glb"]
    assert bones > 40 and keys > 100 and has_mesh
    skels_frames = g["skels_take"][3]  # the stored clip when exporting: dev.skels clip 2
    for ext in ("pose", "npz"):
        seq = load_keypoints(exports / f"take.{ext}", normalise=False)[0]
        assert seq.num_frames == skels_frames and seq.joints.shape[1:] == (50, 3), ext


def test_disable_and_uninstall_leave_nothing(installed_run):
    out, _exports, user, _log = installed_run
    assert out["left_after_disable"] == [] and not out["scene_prop_after_disable"]
    assert out["uninstall"] == "" and not out["enabled_after"] and not out["installed_after"]
    assert not (user / "extensions" / "user_default" / "signgen").exists()
