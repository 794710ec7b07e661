"""The extension zip: built by scripts/build_extension.py with Blender's own builder, installed
into a fresh user extensions repository with `bpy.ops.extensions.package_install_files`, enabled
and used as a user would (in a subprocess, so the install never touches this Blender)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

from file_modules import load_script

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def _builder():
    return load_script("build_extension.py", "build_extension")


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("dist")
    (zip_path,) = _builder().build(tmp / "dist", build_dir=tmp / "build")
    return zip_path


def test_zip_holds_the_extension_and_nothing_else(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    for needed in ("app/take.py", "app/blender/bake.py", "app/blender/default_character.py",
                   "planner/planner.py", "signgen_addon/registration.py", "core/kals.py",
                   "scripts/signgen_batch.py"):
        assert needed in names
    assert any(n.startswith("rigs/presets/") and n.endswith(".json") for n in names)
    for banned in ("tests/", "bench/", ".venv/", ".git/", "build/", "runs/"):
        assert not any(n.startswith(banned) for n in names), banned
    assert not any(n.endswith((".pyc", ".zip")) or "__pycache__" in n for n in names)
    if (ROOT / "model" / "assets" / "bundled.onnx").is_file():  # the model, not its training log
        assert "model/assets/bundled.onnx" in names
        assert not any(n.startswith("model/assets/") and n.endswith((".png", ".jsonl"))
                       for n in names)
    assert "scripts/train.py" not in names and "scripts/setup.sh" not in names
    # Built without --wheels: no wheels inside, and the zipped manifest lists none.
    assert not any(n.startswith("wheels/") or n.endswith(".whl") for n in names)
    manifest = tomllib.loads(zipfile.ZipFile(built_zip).read("blender_manifest.toml").decode())
    assert "wheels" not in manifest and manifest["id"] == "signgen"


def test_manifest_validation_names_the_problems(tmp_path):
    builder = _builder()
    bad = tmp_path / "blender_manifest.toml"
    bad.write_text('schema_version = "1.0.0"\nid = "sign gen"\nversion = "1.0"\n'
                   '[build]\npaths_exclude_pattern = ["/tests/"]\n', encoding="utf-8")
    with pytest.raises(builder.BuildError) as err:
        builder.validate_manifest(bad)
    message = str(err.value)
    for part in ("missing field 'name'", "not a Python identifier", "not MAJOR.MINOR.PATCH",
                 "lacks '/bench/'"):
        assert part in message
    assert builder.validate_manifest(ROOT / "blender_manifest.toml")["id"] == "signgen"


_USER_SCRIPT = textwrap.dedent('''
    import json, sys
    import bpy
    import addon_utils
    zip_path, rig_path, skels, result_path = sys.argv[-4:]
    out = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                             enable_on_install=True)
    name = "bl_ext.user_default.signgen"
    out["enabled"] = name in bpy.context.preferences.addons
    out["op_module"] = bpy.types.SIGNGEN_OT_import_keypoints.__module__
    out["repo_package_loaded"] = "signgen" in sys.modules
    prefs = bpy.context.preferences.addons[name].preferences
    out["prefs"] = [prefs.backend, prefs.checkpoint_path]
    bpy.ops.import_scene.gltf(filepath=rig_path)
    rig = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = rig
    bpy.ops.signgen.import_keypoints(filepath=skels, clip_index=1, bake=True)
    out["action"] = rig.animation_data.action.name
    out["preset"] = bpy.context.scene.signgen.detected_preset
    out["violations"] = len(bpy.context.scene.signgen.violations)
    # A missing checkpoint set in the preferences: a clear error, nothing changed.
    prefs.checkpoint_path = "/nonexistent/model.pt"
    settings = bpy.context.scene.signgen
    settings.text, settings.sign_language = "Guten Morgen", "gsg"
    actions = sorted(a.name for a in bpy.data.actions)
    try:
        bpy.ops.signgen.sign()
        out["missing_checkpoint"] = "no error"
    except RuntimeError as exc:
        out["missing_checkpoint"] = str(exc)
    out["unchanged"] = actions == sorted(a.name for a in bpy.data.actions)
    # The bundled generator, as shipped in the zip.
    prefs.checkpoint_path = ""
    bpy.ops.signgen.sign()
    out["signed"] = [settings.last_action, settings.plan_words]
    addon_utils.disable(name, default_set=True)
    out["left_after_disable"] = [n for n in dir(bpy.types) if "SIGNGEN" in n.upper()]
    out["scene_prop_after_disable"] = hasattr(bpy.types.Scene, "signgen")
    open(result_path, "w").write(json.dumps(out))
''')


def test_installed_zip_enables_and_bakes(built_zip, shared_rigs, shared_data, tmp_path):
    script = tmp_path / "user.py"
    script.write_text(_USER_SCRIPT, encoding="utf-8")
    result = tmp_path / "result.json"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    proc = subprocess.run(
        [sys.executable, str(script), str(built_zip), str(shared_rigs / "mpfb_game_engine.glb"),
         str(shared_data / "phoenix14t_pt50" / "dev.skels"), str(result)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(result.read_text())
    assert out["enabled"] and out["prefs"] == ["auto", ""]
    # The operators are the installed copy's, never the repository's package.
    assert out["op_module"].startswith("bl_ext.user_default.signgen.")
    assert not out["repo_package_loaded"]
    assert out["action"].startswith("SignGen") and out["preset"].startswith("Unreal")
    assert out["violations"] > 0
    assert "Checkpoint not found: /nonexistent/model.pt" in out["missing_checkpoint"]
    assert out["unchanged"]
    assert out["signed"][0].startswith("SignGen") and "[generated]" in out["signed"][1]
    assert out["left_after_disable"] == [] and not out["scene_prop_after_disable"]
    installed = tmp_path / "user" / "extensions" / "user_default" / "signgen"
    assert (installed / "blender_manifest.toml").is_file()
    assert not (installed / "tests").exists()
