"""load_keypoints / save_keypoints dispatch over every shared data type, and signgen_inspect."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import detect_format, load_keypoints, save_keypoints
from signgen.core.sequence import KeypointError

ROOT = Path(__file__).resolve().parents[1]


def _samples(shared_data: Path) -> dict[str, Path]:
    return {
        "pt_skels": shared_data / "phoenix14t_pt50" / "train",
        "pose": shared_data / "lexicon_sgg" / "sgg" / "pizza.pose",
        "pose_dgs": shared_data / "dgs_corpus_sample" / "test" / "test_3_original.pose",
        "openpose_json": shared_data / "how2sign_openpose" / "clips" / "dev" / "json"
                         / "_2FBDaOPYig_3-3-rgb_front",
    }


def test_dispatch_every_type(shared_data: Path, tmp_path: Path) -> None:
    for kind, path in _samples(shared_data).items():
        assert detect_format(path) == kind.split("_dgs")[0]
        seqs = load_keypoints(path)
        assert seqs and all(s.joints.shape[1:] == (50, 3) for s in seqs)
        seq = seqs[0]
        assert "gaps" in seq.meta and seq.meta["source"].startswith(str(path))
        for suffix in (".pose", ".npz", ".bvh"):
            out = save_keypoints(seq, tmp_path / f"{kind}{suffix}")
            assert detect_format(out) == suffix[1:]
            back = load_keypoints(out)[0]
            assert back.num_frames == seq.num_frames
            if suffix != ".bvh":  # .bvh keeps no confidence
                np.testing.assert_allclose(back.joints[seq.mask], seq.joints[seq.mask], atol=1e-4)


def test_gap_filling_and_resampling_options(shared_data: Path) -> None:
    path = _samples(shared_data)["pose"]  # 24 fps, hands partly missing
    raw = load_keypoints(path, fill_gaps=False)[0]
    filled = load_keypoints(path)[0]
    assert filled.mask.sum() > raw.mask.sum()
    assert filled.meta["gaps"]["filled"] > 0
    unfilled = filled.meta["gaps"]["unfilled"]
    assert all(reason in ("long", "edge") for _, _, _, reason in unfilled)
    at25 = load_keypoints(path, fps=25.0)[0]
    assert at25.fps == 25.0 and at25.num_frames == int((raw.num_frames - 1) / 24 * 25) + 1


def test_bad_paths(shared_data: Path, tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "frame.json").write_text("{}")
    (tmp_path / "empty_dir").mkdir()
    (tmp_path / "empty.pose").write_bytes(b"")
    (tmp_path / "empty.npz").write_bytes(b"")
    cases = {tmp_path / "notes.txt": "unknown keypoint format",
             tmp_path / "frame.json": "pass the folder",
             tmp_path / "empty_dir": "without OpenPose",
             tmp_path / "nothing_here": "no such file",
             tmp_path / "empty.pose": "empty",
             tmp_path / "empty.npz": "empty"}
    for path, message in cases.items():
        with pytest.raises(KeypointError, match=message) as info:
            load_keypoints(path)
        assert str(path) in str(info.value)
    with pytest.raises(KeypointError, match="cannot write"):
        seq = load_keypoints(shared_data / "phoenix14t_pt50" / "dev")[0]
        save_keypoints(seq, tmp_path / "x.csv")


def test_inspect_script(shared_data: Path, tmp_path: Path) -> None:
    path = _samples(shared_data)["pose"]
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "signgen_inspect.py"), str(path),
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    out = run.stdout
    for needle in ("format: pose", "sequences: 1", "frames 53", "fps 24", "duration 2.21 s",
                   "joints with missing data", "bone-length stability", "left_elbow->left_wrist"):
        assert needle in out, needle
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == ["pizza.bvh", "pizza.pose"]
    assert "text: pizza" in out and "gloss: Pizza" in out
    assert load_keypoints(tmp_path / "pizza.pose")[0].num_frames == 53


def test_inspect_script_phoenix_and_errors(shared_data: Path, tmp_path: Path) -> None:
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "signgen_inspect.py"),
                          str(shared_data / "phoenix14t_pt50" / "dev.skels"),
                          "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "sequences: 5" in run.stdout and "text: tiefer luftdruck" in run.stdout
    assert len(list(tmp_path.glob("*.bvh"))) == 5
    bad = tmp_path / "bad.skels"
    bad.write_text("1 2 3\n")
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "signgen_inspect.py"), str(bad)],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 2 and str(bad) in run.stderr and "151" in run.stderr
