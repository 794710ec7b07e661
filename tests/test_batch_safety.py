"""Issue 15, batch side: Ctrl-C stops a real batch subprocess at once, in whichever step it
lands, leaving only finished items' files (exit 130); bad arguments are exit 2 with one line
and create nothing; a bad CSV row fails that item only, naming the file's line."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "signgen_batch.py"


def run_batch(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


# ------------------------------------------------------------------ argument errors: rc 2

@pytest.mark.parametrize("case, message", [
    ("out_is_file", "--out .*is a file, not a folder"),
    ("missing_input", "--input .*none.csv: file not found"),
    ("missing_keypoints", "--keypoints .*none.pose: file or folder not found"),
    ("missing_checkpoint", "--checkpoint .*none.pt: file not found"),
    ("missing_rig", "--rig .*none.glb: file not found"),
    ("no_input", "give --text, --input, --keypoints or --video"),
    ("bad_export", "unknown format"),
    ("zero_speed", "--speed 0: must be a positive number"),
    ("zero_step", "--frame-step 0: must be 1 or more"),
    ("negative_max_frames", "--max-frames -1"),
    ("bad_resolution", "--resolution 0x10"),
    ("unknown_flag", "unrecognized arguments: --colour"),
    ("not_utf8_input", "--input .*latin1.txt: cannot read it as UTF-8"),
    ("huge_start_frame", "--start-frame 2000000: must lie within"),
    ("unknown_preset", "--preset 'Mixamoo': unknown; choose from .*'Mixamo'"),
    ("unknown_sign_language", "--sign-language: unknown sign language 'xyz'; available: .*sgg"),
    ("bad_spoken_language", "--language 'German': expected a 2- or 3-letter language code"),
])
def test_bad_arguments_exit_2_with_one_line_and_create_nothing(tmp_path, case, message):
    import re
    out = tmp_path / "out"
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    latin1 = tmp_path / "latin1.txt"
    latin1.write_bytes("Grüße\n".encode("latin-1"))
    args = {
        "out_is_file": ["--text", "x", "--out", str(a_file)],
        "missing_input": ["--input", str(tmp_path / "none.csv"), "--out", str(out)],
        "missing_keypoints": ["--keypoints", str(tmp_path / "none.pose"), "--out", str(out)],
        "missing_checkpoint": ["--text", "x", "--checkpoint", str(tmp_path / "none.pt"),
                               "--out", str(out)],
        "missing_rig": ["--text", "x", "--rig", str(tmp_path / "none.glb"), "--out", str(out)],
        "no_input": ["--out", str(out)],
        "bad_export": ["--text", "x", "--export", "obj", "--out", str(out)],
        "zero_speed": ["--text", "x", "--speed", "0", "--out", str(out)],
        "zero_step": ["--text", "x", "--frame-step", "0", "--out", str(out)],
        "negative_max_frames": ["--text", "x", "--max-frames", "-1", "--out", str(out)],
        "bad_resolution": ["--text", "x", "--resolution", "0x10", "--out", str(out)],
        "unknown_flag": ["--text", "x", "--colour", "red", "--out", str(out)],
        "not_utf8_input": ["--input", str(latin1), "--out", str(out)],
        "huge_start_frame": ["--text", "x", "--start-frame", "2000000", "--out", str(out)],
        "unknown_preset": ["--text", "x", "--preset", "Mixamoo", "--out", str(out)],
        "unknown_sign_language": ["--text", "x", "--sign-language", "xyz", "--out", str(out)],
        "bad_spoken_language": ["--text", "x", "--language", "German", "--out", str(out)],
    }[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = run_batch(*args, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("signgen_batch: error: "), proc.stderr
    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in proc.stderr and not proc.stdout.strip()
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # --out not created


@pytest.mark.bpy
@pytest.mark.slow
@pytest.mark.parametrize("case, message", [
    ("no_such_rig_object", "--rig .*mpfb_game_engine.glb: cannot prepare the rig: the rig file "
                           "has no armature object 'Nope'"),
    ("corrupt_rig_file", "--rig .*broken.glb: cannot prepare the rig: "),
])
def test_a_rig_that_cannot_be_used_is_exit_2_and_creates_nothing(shared_rigs, tmp_path, case,
                                                                  message):
    import re
    out = tmp_path / "out"
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF but not really")
    rig = ["--rig", str(shared_rigs / "mpfb_game_engine.glb"), "--rig-object", "Nope"] \
        if case == "no_such_rig_object" else ["--rig", str(broken)]
    proc = run_batch("--text", "pizza", *rig, "--out", str(out))
    assert proc.returncode == 2, proc.stderr[-2000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("signgen_batch: error: ") and re.search(message, last), last
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def _listed(summary: dict) -> set[str]:
    return {"summary.json"} | {f.split("/")[0] for i in summary["items"] for f in i["files"]}


@pytest.mark.bpy
@pytest.mark.slow
def test_a_bad_csv_row_fails_only_that_item_and_names_the_files_line(shared_rigs, tmp_path):
    out = tmp_path / "out"
    sentences = tmp_path / "sentences.csv"
    sentences.write_text("id,text\nhallo\npizza,pizza\n\n,kind\n", encoding="utf-8")
    proc = run_batch("--input", str(sentences), "--sign-language", "sgg", "--no-blend",
                     "--rig", str(shared_rigs / "mpfb_game_engine.glb"), "--out", str(out))
    assert proc.returncode == 1, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    items = {i["id"]: i for i in summary["items"]}
    assert list(items) == ["hallo", "pizza", "sentences_line_5"]
    assert items["hallo"]["status"] == "failed"
    assert items["hallo"]["error"] == ("sentences.csv line 2: expected id,text[,language], got "
                                       "1 column")
    assert items["sentences_line_5"]["error"].startswith("sentences.csv line 5:")
    assert items["pizza"]["status"] == "ok" and summary["ok"] == 1 and summary["failed"] == 2
    assert set(os.listdir(out)) == _listed(summary)


# ------------------------------------------------------------------ Ctrl-C

INTERRUPTS = {
    # step to interrupt -> (the item it interrupts, extra arguments)
    "planning": ("text_001", ["--text", "am montag regnet es", "--text", "pizza",
                              "--sign-language", "sgg", "--export", "bvh"]),
    "baking": ("dev_002", ["--export", "bvh"]),
    "exporting bvh": ("dev_002", ["--export", "bvh,glb"]),
    "exporting glb": ("dev_002", ["--export", "bvh,glb"]),
    "rendering": ("dev_002", ["--render", "frames", "--max-frames", "40",
                              "--resolution", "96x72"]),
}


@pytest.mark.bpy
@pytest.mark.slow
@pytest.mark.parametrize("target", list(INTERRUPTS))
def test_ctrl_c_stops_the_batch_and_leaves_only_finished_items(shared_data, shared_rigs,
                                                              tmp_path, target):
    item, extra = INTERRUPTS[target]
    out = tmp_path / "out"
    inputs = [] if item.startswith("text") else [
        "--keypoints", str(shared_data / "phoenix14t_pt50" / "dev.skels")]
    proc = subprocess.Popen(
        [sys.executable, "-u", str(SCRIPT), *inputs, *extra,
         "--rig", str(shared_rigs / "mpfb_game_engine.glb"), "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    marker = f"signgen_batch: {item}: {target}"
    seen: list[str] = []
    deadline = time.monotonic() + 400
    try:
        for line in proc.stdout:  # each step prints its line as it starts
            seen.append(line.rstrip())
            if line.rstrip() == marker:
                proc.send_signal(signal.SIGINT)
                break
            assert time.monotonic() < deadline, seen[-5:]
        else:
            pytest.fail(f"the batch ended before {marker!r}: {seen[-5:]}")
        rest, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    interrupted = summary["interrupted"]
    assert interrupted["id"] == item and interrupted["step"] == target, interrupted
    finished = [i["id"] for i in summary["items"]]
    assert finished == ([] if item == "text_001" else ["dev_001"])
    assert all(i["status"] == "ok" for i in summary["items"])
    # Only the finished items' listed files (and the summary) are left; nothing of the rest.
    assert set(os.listdir(out)) == _listed(summary), (os.listdir(out), interrupted)
    for entry in summary["items"]:
        for name in entry["files"]:
            assert (out / name).stat().st_size > 0
    # The last word is ours (an exporter may have printed its own traceback on the way out).
    assert err.strip().splitlines()[-1].startswith(
        f"signgen_batch: interrupted (Ctrl-C) while {target} of {item}; "), err[-2000:]
    assert f"{item}: failed" not in rest  # stopped, not recorded as a failed item
