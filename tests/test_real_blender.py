"""The extension in a REAL Blender binary (Debian 13's Blender 4.3.2, Python 3.13, made by
scripts/real_blender.sh in a cache folder outside the repository), not the bpy module:

* the zip built with --wheels installed with `blender --command extension install-file`
  into a fresh user folder, enabled, and every operator driven from the installed package
  (the same user script as tests/test_installed_operators.py) while the root's own
  onnxruntime/pose-format are hidden, so the zip's cp313 wheels must load;
* the batch script as `blender -b --factory-startup --python scripts/signgen_batch.py -- ...`
  with rendered frames, its .blend reopened by the same binary and its take checked, and the
  take compared with the same batch run through the .venv's bpy 5.0.1;
* uninstalling leaves nothing registered.

A Blender that cannot be set up (no root, no network on the first run) FAILS these tests with
the reason; nothing here is skipped.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import load_keypoints

from file_modules import load_module, load_script

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
SENTENCE = "Guten Morgen, wie geht es dir?"

pytestmark = [pytest.mark.real_blender, pytest.mark.slow]



@pytest.fixture(scope="session")
def blender() -> Path:
    """The wrapper printed by scripts/real_blender.sh (set up on first use, cached after)."""
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "real_blender.sh")],
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        pytest.fail(f"the real Blender cannot be set up (scripts/real_blender.sh exit "
                    f"{proc.returncode}): {proc.stderr[-3000:]}", pytrace=False)
    return Path(proc.stdout.strip().splitlines()[-1])


def run_blender(blender: Path, *args: str, cwd: Path, env: dict | None = None,
                timeout: int = 900) -> subprocess.CompletedProcess:
    """The real binary, with the repository and ../shared bound at the same paths."""
    env = dict(os.environ if env is None else env)
    env["SIGNGEN_BIND"] = f"{ROOT}:{SHARED}"
    env.pop("PYTHONPATH", None)
    return subprocess.run([str(blender), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


# ---- the installed extension, every operator

@pytest.fixture(scope="module")
def installed(blender, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("real_installed")
    builder = load_script("build_extension.py", "build_extension_real")
    (zip_path,) = builder.build(tmp / "dist", wheels=True, build_dir=tmp / "build")
    user, out_dir = tmp / "user", tmp / "exports"
    out_dir.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user), SIGNGEN_HIDE_SITE_PACKAGES="1")
    # Blender's own command-line installer, as the user ran it.
    install = run_blender(blender, "--command", "extension", "install-file", "-r",
                          "user_default", "-e", str(zip_path), cwd=tmp, env=env)
    # The operators, from the installed package (the script re-installs the same zip first).
    script = tmp / "user.py"
    script.write_text(load_module(ROOT / "tests" / "test_installed_operators.py",
                            "installed_ops_script")._SCRIPT, encoding="utf-8")
    result = tmp / "result.json"
    proc = run_blender(blender, "-b", "--python-exit-code", "1", "--python", str(script), "--",
                       str(zip_path), str(SHARED / "rigs"), str(SHARED / "data"), str(out_dir),
                       str(result), cwd=tmp, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    # After the uninstall: a fresh Blender with the same user folder sees no SignGen.
    after = run_blender(blender, "-b", "--python-exit-code", "1", "--python-expr", textwrap.dedent(
        f'''
        import bpy, json, sys
        import addon_utils
        names = [m.__name__ for m in addon_utils.modules(refresh=True)]
        json.dump({{"modules": [n for n in names if "signgen" in n],
                   "types": [n for n in dir(bpy.types) if "SIGNGEN" in n.upper()],
                   "ops": hasattr(bpy.ops, "signgen") and len(dir(bpy.ops.signgen)),
                   "loaded": [n for n in sys.modules if "signgen" in n]}},
                  open({str(tmp / "after.json")!r}, "w"))
        '''), cwd=tmp, env=env)
    assert after.returncode == 0, after.stderr[-3000:]
    return {"install": install, "out": json.loads(result.read_text()), "exports": out_dir,
            "user": user, "log": proc.stdout + proc.stderr,
            "after": json.loads((tmp / "after.json").read_text())}


def test_command_line_install_of_the_wheels_zip(installed):
    proc = installed["install"]
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Installed" in proc.stdout + proc.stderr
    assert "incompatible" not in proc.stdout + proc.stderr


def test_installed_operators_come_from_the_zip_and_its_cp313_wheels(installed):
    out, user = installed["out"], installed["user"]
    assert out["enabled"] and not out["repo_signgen_imported"]
    package = user / "extensions" / "user_default" / "signgen"
    assert Path(out["module_file"]) == package / "__init__.py"
    assert out["op_module"].startswith("bl_ext.user_default.signgen.")
    site = user / "extensions" / ".local" / "lib" / "python3.13" / "site-packages"
    assert Path(out["rigify"]["onnxruntime_file"]).is_relative_to(site)
    assert Path(out["game_engine"]["pose_format_file"]).is_relative_to(site)


def test_bad_input_errors_in_the_real_binary(installed):
    bad = installed["out"]["bad"]
    assert "not an armature" in bad["detect_mesh_only"]
    assert "Type a sentence" in bad["generate_empty"]
    assert "no_such_clip.pose" in bad["import_missing"]
    assert bad["unchanged"] and bad["nothing_stored"] and bad["no_export_file"]


def test_sign_on_the_default_character(installed):
    r = installed["out"]["rigify"]
    assert r["add"] == "" and r["human"][0] == "ARMATURE" and r["human"][1] > 100
    assert r["detect"] == "" and r["detected"].startswith("Rigify")
    assert r["generate"] == "" and r["preview_empties"] == 50 and r["generated_frames"] > 10
    if (ROOT / "model" / "assets" / "bundled.onnx").is_file():
        assert r["generators"][0][0] == "onnx"  # the bundled model on the wheel's onnxruntime
    assert r["retarget"] == ""
    name, existed, keys, last = r["take"]
    assert name.startswith("SignGen") and not existed and last == name and keys > 100


def test_real_rig_pose_import_and_exports(installed, shared_data):
    out = installed["out"]
    g = out["game_engine"]
    assert g["sign"] == "" and g["sign_take"][2] > 100 and g["sign_take"][3].startswith("Unreal")
    assert g["skels"] == "" and g["violations"] > 0 and g["highlighted"]
    assert g["jump"] == "" and g["jump_state"][0] == g["jump_state"][1]
    pose = shared_data / "dgs_corpus_sample" / "test" / "test_10_original.pose"
    assert g["pose"] == "" and g["pose_frames"] == load_keypoints(pose)[0].num_frames > 10
    for fmt in ("BVH", "GLB", "POSE", "NPZ"):
        assert g["export_" + fmt] == "", fmt
    frames = g["export_frames"][1] - g["export_frames"][0] + 1
    bones, keys, frame_range = out["reimport"]["bvh"]  # re-imported by Blender 4.3's importers
    assert bones > 40 and keys > frames and frame_range[1] - frame_range[0] >= frames - 2
    bones, keys, has_mesh = out["reimport"]["glb"]
    assert bones > 40 and keys > 100 and has_mesh
    seq = load_keypoints(installed["exports"] / "take.pose", normalise=False)[0]
    assert seq.num_frames == g["skels_take"][3] and seq.joints.shape[1:] == (50, 3)


def test_uninstall_leaves_nothing_registered(installed):
    out, after = installed["out"], installed["after"]
    assert out["left_after_disable"] == [] and not out["scene_prop_after_disable"]
    assert out["uninstall"] == "" and not out["enabled_after"] and not out["installed_after"]
    assert after == {"modules": [], "types": [], "ops": 0, "loaded": []} or \
        (after["modules"] == [] and after["types"] == [] and after["loaded"] == []
         and not after["ops"]), after
    assert not (installed["user"] / "extensions" / "user_default" / "signgen").exists()
    # ... and Blender removed the wheels it had unpacked for it
    site = installed["user"] / "extensions" / ".local" / "lib" / "python3.13" / "site-packages"
    assert not (site / "onnxruntime").exists() and not (site / "pose_format").exists()


# ---- the batch script in the real binary, its .blend reopened

_READ_TAKE = textwrap.dedent('''
    import bpy, json, sys
    blend, frames, result = sys.argv[-3:]
    frames = json.loads(frames)
    scene = bpy.context.scene
    rig = bpy.data.objects["SignGen Character"]
    action = rig.animation_data.action

    def curves(action):
        if hasattr(action, "layers") and len(action.layers):
            return [c for layer in action.layers for strip in layer.strips
                    for bag in strip.channelbags for c in bag.fcurves]
        return list(action.fcurves)

    out = {"version": bpy.app.version_string, "action": action.name,
           "frame_range": list(action.frame_range), "scene": [scene.frame_start, scene.frame_end],
           "markers": sorted([m.name, m.frame] for m in scene.timeline_markers)}
    record = json.loads(rig["signgen_highlight"])
    out["record_markers"] = sorted(record["markers"])
    out["highlight_bones"] = sorted(record["bones"])
    by_path = {(c.data_path, c.array_index): c for c in curves(action)}
    red = []  # per highlighted bone: (frames flagged, of which drawn red)
    for bone in record["bones"]:
        flag = by_path[(f'pose.bones["{bone}"]["signgen_kals"]', 0)]
        colour = [by_path[(f'pose.bones["{bone}"].color.custom.normal', i)] for i in range(3)]
        on = [f for f in range(scene.frame_start, scene.frame_end + 1) if flag.evaluate(f) > 0.5]
        drawn = [f for f in on if colour[0].evaluate(f) > 0.9 and colour[1].evaluate(f) < 0.2]
        red.append([len(on), len(drawn), rig.pose.bones[bone].color.palette])
    out["red"] = red
    # The pose: world-space heads of the arm and hand bones at the given frames.
    names = sorted(b.name for b in rig.pose.bones if b.name.startswith(("DEF-hand", "DEF-f_",
                   "DEF-forearm", "DEF-upper_arm", "DEF-thumb")))
    heads = []
    for f in frames:
        scene.frame_set(f)
        heads.append([list(rig.matrix_world @ rig.pose.bones[n].head) for n in names])
    out["bones"], out["heads"] = names, heads
    open(result, "w").write(json.dumps(out))
''')


def _batch(command: list[str], out: Path, cwd: Path, **kw) -> dict:
    args = ["--", "--text", SENTENCE, "--out", str(out), "--render", "frames",
            "--frame-step", "20", "--resolution", "160x120", "--export", "bvh"]
    proc = kw.pop("runner")(*command, *args, cwd=cwd)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    (item,) = json.loads((out / "summary.json").read_text())["items"]
    assert item["status"] == "ok", item
    return item


@pytest.fixture(scope="module")
def batch(blender, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("real_batch")
    script = str(ROOT / "scripts" / "signgen_batch.py")
    real = _batch(["-b", "--factory-startup", "--python-exit-code", "1", "--python", script],
                  tmp / "real", tmp, runner=lambda *a, cwd: run_blender(blender, *a, cwd=cwd))
    # The same command through the .venv's bpy module (5.0.1): the independent reference.
    module = _batch([sys.executable, script], tmp / "module", tmp,
                    runner=lambda *a, cwd: subprocess.run(list(a), cwd=cwd, capture_output=True,
                                                          text=True, timeout=900))
    frames = [real["frame_start"], (real["frame_start"] + real["frame_end"]) // 2,
              real["frame_end"]]
    taken = {}
    for name, item in (("real", real), ("module", module)):
        blend = tmp / name / f"{item['id']}.blend"
        result = tmp / f"{name}_take.json"
        command = ["-b", str(blend), "--python-exit-code", "1", "--python-expr",
                   _READ_TAKE, "--", str(blend), json.dumps(frames), str(result)]
        if name == "real":  # reopened by the same binary that wrote it
            proc = run_blender(blender, *command, cwd=tmp)
        else:  # and the 5.0.1 file by bpy 5.0.1
            proc = subprocess.run([sys.executable, "-c", "import bpy, sys; "
                                   "bpy.ops.wm.open_mainfile(filepath=sys.argv[1]); "
                                   "exec(sys.argv[2])", str(blend), _READ_TAKE, "--",
                                   str(blend), json.dumps(frames), str(result)],
                                  cwd=tmp, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
        taken[name] = json.loads(result.read_text())
    return {"real": real, "module": module, "take": taken, "out": tmp / "real"}


def test_batch_in_the_real_binary_renders_frames(batch):
    item, out = batch["real"], batch["out"]
    assert item["frames"] == item["frame_end"] - item["frame_start"] + 1 > 60
    frames = sorted((out / f"{item['id']}_frames").glob("frame_*.png"))
    assert [f.name for f in frames] == [
        f"frame_{k:04d}.png" for k in range(item["frame_start"], item["frame_end"] + 1, 20)]
    assert all(f.stat().st_size > 2000 for f in frames)
    assert (out / f"{item['id']}.bvh").stat().st_size > 10000
    assert not [p for p in out.rglob(".*")], "temporary files left behind"


def test_reopened_blend_holds_the_take(batch):
    item, take = batch["real"], batch["take"]["real"]
    assert take["version"].startswith("4.3")
    assert take["action"].startswith("SignGen")
    assert take["scene"] == [item["frame_start"], item["frame_end"]]
    first, last = take["frame_range"]
    assert abs(first - item["frame_start"]) <= 1 and abs(last - item["frame_end"]) <= 1
    # Highlights: every recorded marker is in the scene, every highlighted bone is drawn red on
    # exactly its flagged frames.
    assert take["record_markers"] and set(map(tuple, take["record_markers"])) <= set(
        map(tuple, take["markers"]))
    assert take["red"] and all(on > 0 and drawn == on and palette == "CUSTOM"
                               for on, drawn, palette in take["red"]), take["red"]
    assert item["kals_spans"] > 0


def test_real_binary_take_matches_the_bpy_module(batch):
    """Blender 4.3.2 (Python 3.13, numpy 2) and bpy 5.0.1 (Python 3.11, numpy 1.26) bake the
    same sentence to the same take: same frames, KALS result and bone positions."""
    real, module = batch["real"], batch["module"]
    for key in ("frame_start", "frame_end", "frames", "kals_spans", "kvr", "preset"):
        assert real[key] == module[key], key
    a, b = batch["take"]["real"], batch["take"]["module"]
    assert a["bones"] == b["bones"] and len(a["bones"]) > 20
    assert a["highlight_bones"] == b["highlight_bones"]
    gap = np.abs(np.array(a["heads"]) - np.array(b["heads"])).max()
    assert gap < 1e-4, gap  # metres
