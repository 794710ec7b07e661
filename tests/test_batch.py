"""scripts/signgen_batch.py end to end, as a subprocess: real keypoint files and lexicon
sentences in, baked .blend files, exports, renders, violation reports and summary.json out."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "signgen_batch.py"

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def run_batch(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _png(path: Path) -> np.ndarray:
    """(H, W, 3) RGB of a PNG, top row first."""
    import bpy
    image = bpy.data.images.load(str(path))
    w, h = image.size
    pixels = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(h, w, 4)[::-1, :, :3]


def test_default_character_renders_frames_that_differ_at_the_hands(shared_data, tmp_path):
    out = tmp_path / "out"
    clip = shared_data / "phoenix14t_pt50" / "dev.skels"
    proc = run_batch("--", "--keypoints", str(clip), "--render", "frames", "--max-frames", "2",
                     "--resolution", "160x120", "--export", "bvh,pose", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert [i["id"] for i in summary["items"]] == [f"dev_{k:03d}" for k in range(1, 6)]
    assert all(i["status"] == "ok" for i in summary["items"])
    item = summary["items"][1]  # one .skels line a clip; clip 2 is 111 frames at 25 fps
    assert item["preset"].startswith("Rigify") and item["source_frames"] == 111
    assert item["frames"] == item["frame_end"] - item["frame_start"] + 1 > 100
    report = json.loads((out / "dev_002_violations.json").read_text())
    assert item["kals_spans"] == len(report["spans"])
    # the merged rows the panel lists, worst first, each with its severity and scene frames
    rows = report["violations"]
    assert item["kals_violations"] == len(rows) < len(report["spans"])
    assert sum(r["num_spans"] for r in rows) == len(report["spans"])
    assert [r["score"] for r in rows] == sorted((r["score"] for r in rows), reverse=True)
    assert all(r["severity"] > 0 and r["scene_frame_start"] <= r["scene_frame_end"] and r["text"]
               for r in rows)
    assert {s["rule"] for s in report["summary"]} == {r["rule"] for r in rows}
    frames = sorted((out / "dev_002_frames").glob("frame_*.png"))
    assert len(frames) == 2
    assert {f.name for f in frames} == {f"frame_{item['frame_start']:04d}.png",
                                        f"frame_{item['frame_end']:04d}.png"}
    for name in ("dev_002.blend", "dev_002.bvh", "dev_002.pose"):
        assert (out / name).stat().st_size > 1000 and name in item["files"]
    assert not [p for p in out.rglob(".*")], "temporary files left behind"

    # Where are the hands in each image? Project them with the saved camera.
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    bpy.ops.wm.open_mainfile(filepath=str(out / "dev_002.blend"), load_ui=False)
    scene = bpy.context.scene
    rig = bpy.data.objects["SignGen Character"]
    # the panel's fields come saved with the take (the batch registers the add-on to save them)
    package = sys.modules["signgen"]
    register_here = not hasattr(bpy.types.Scene, "signgen")
    if register_here:
        package.register()
    try:
        assert scene.signgen.last_action == item["action"] and scene.signgen.last_kvr >= 0
        # the list holds the merged rows the JSON report has (not the raw spans)
        assert len(scene.signgen.violations) == item["kals_violations"] == len(rows)
        assert [(v.bone, v.frame_start, v.frame_end) for v in scene.signgen.violations] == \
            [(r["bone"], r["scene_frame_start"], r["scene_frame_end"]) for r in rows]
    finally:
        if register_here:
            package.unregister()
    images = [_png(f) for f in frames]
    h, w = images[0].shape[:2]
    diff = np.abs(images[0] - images[1]).max(axis=2)
    hand_diffs = []
    for frame in (item["frame_start"], item["frame_end"]):
        scene.frame_set(frame)
        for bone in ("DEF-hand.L", "DEF-hand.R", "DEF-forearm.L", "DEF-forearm.R"):
            p = world_to_camera_view(scene, scene.camera,
                                     rig.matrix_world @ rig.pose.bones[bone].head)
            assert 0 <= p.x <= 1 and 0 <= p.y <= 1, f"{bone} out of frame at {frame}"
            x, y = int(p.x * (w - 1)), int((1 - p.y) * (h - 1))
            window = diff[max(y - 5, 0):y + 6, max(x - 5, 0):x + 6]
            hand_diffs.append(float(window.mean()))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert max(hand_diffs) > 0.1, hand_diffs  # the arms moved between the two frames
    corners = np.concatenate([diff[:8, :8].ravel(), diff[:8, -8:].ravel()])
    assert corners.max() < 0.02  # ... while the background stayed the same
    assert (diff > 0.1).mean() > 0.01


def test_mixed_items_on_an_mpfb_rig(shared_data, shared_rigs, tmp_path):
    out = tmp_path / "out"
    sentences = tmp_path / "sentences.csv"
    sentences.write_text("id,text,language\npizza,pizza essen,de\nspelled,#kind,de\n"
                         "weather,am montag regnet es,de\n", encoding="utf-8")
    pose = shared_data / "dgs_corpus_sample" / "test" / "test_10_original.pose"
    broken = tmp_path / "broken.pose"
    broken.write_bytes(b"\x00not a pose file")
    proc = run_batch("--input", str(sentences), "--keypoints", str(pose), str(broken),
                     "--sign-language", "sgg", "--rig", str(shared_rigs / "mpfb_game_engine.glb"),
                     "--export", "glb", "--nla", "--render", "movie", "--resolution", "64x48",
                     "--frame-step", "6",
                     "--out", str(out))
    assert proc.returncode == 1, proc.stderr[-3000:]  # one item failed
    summary = json.loads((out / "summary.json").read_text())
    items = {i["id"]: i for i in summary["items"]}
    assert list(items) == ["pizza", "spelled", "weather", "test_10_original", "broken"]
    assert summary["ok"] == 4 and summary["failed"] == 1
    assert items["broken"]["status"] == "failed" and "broken.pose" in items["broken"]["error"]
    assert [w["kind"] for w in items["pizza"]["words"]] == ["lexicon", "lexicon"]
    assert items["spelled"]["words"] == [{"word": "kind", "kind": "fingerspelled"}]
    assert "generated" in {w["kind"] for w in items["weather"]["words"]}  # bundled generator
    for key in ("pizza", "spelled", "weather", "test_10_original"):
        item = items[key]
        assert item["status"] == "ok" and item["preset"].startswith("Unreal")
        assert (out / f"{key}.glb").read_bytes()[:4] == b"glTF"
        assert (out / f"{key}.blend").is_file() and (out / f"{key}_violations.json").is_file()
    assert not (out / "broken.blend").exists()
    import bpy
    movie = bpy.data.movieclips.load(str(out / "pizza.mp4"))
    pizza = items["pizza"]
    assert movie.frame_duration == len(range(pizza["frame_start"], pizza["frame_end"] + 1, 6))
    assert tuple(movie.size) == (64, 48)
    bpy.data.movieclips.remove(movie)


def test_bad_arguments_exit_2(tmp_path):
    assert run_batch("--out", str(tmp_path)).returncode == 2  # no input
    proc = run_batch("--text", "x", "--rig", str(tmp_path / "none.glb"), "--out", str(tmp_path))
    assert proc.returncode == 2 and "file not found" in proc.stderr
    proc = run_batch("--text", "x", "--export", "obj", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown format" in proc.stderr
