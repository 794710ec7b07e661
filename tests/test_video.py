"""Video in: SignGen's CC0 MPFB character rendered signing real PHOENIX keypoints (exact ground
truth), read back by MediaPipe Holistic; the .pose it writes; bad videos; operator and batch."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import load_keypoints
from signgen.core.io.posefile import read_pose
from signgen.core.io.video import read_video
from signgen.core.sequence import KeypointError

from file_modules import load_script

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 6  # a 2-core machine: ~10 s of rendering, ~2 s of Holistic

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def _measure_module():
    return load_script("measure_video_route.py", "measure_video_route")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> tuple[dict, Path]:
    folder = tmp_path_factory.mktemp("video_route")
    report = _measure_module().measure(frames=FRAMES, out=folder)
    return report, folder


def test_recovered_skeleton_matches_the_rendered_rig(rendered) -> None:
    report, _ = rendered
    assert report["frames"] == FRAMES and report["fps"] == 25.0  # PHOENIX rate, from the video
    assert report["body_found"] == 1.0
    assert report["hand_detected"]["left"] >= 0.8 and report["hand_detected"]["right"] >= 0.8
    got = report["video_vs_rig"]
    # measured on these 6 frames: body 0.074, wrists 0.150, fingertips 0.159 shoulder widths
    assert got["body"]["median"] < 0.11
    assert got["wrists"]["median"] < 0.2
    assert got["fingertips"]["median"] < 0.2
    # most of it is a constant per-joint offset (where MediaPipe puts a joint vs the bone
    # head): without it 0.013, 0.029, 0.036
    steady = report["video_vs_rig_offset_removed"]
    assert steady["body"]["median"] < 0.03 and steady["fingertips"]["median"] < 0.06
    control = report["control_swapped_sides"]
    # measured ratios: body and wrists > 2.5; fingertips 2.2 since the place-mode retarget
    # (0.381 vs 0.172: the rig's hands now sit nearer the middle of sign space)
    for group, ratio in (("body", 2.5), ("wrists", 2.5), ("fingertips", 2.0)):
        assert control[group]["median"] > ratio * got[group]["median"], group
    back = report["retargeted_vs_rig"]  # the whole route: video -> skeleton -> the same rig
    # measured: body 0.016-0.019, wrists 0.073 (direction-copy retarget) -> 0.150 with the
    # place-mode default (the wrist goes where the video skeleton's wrist is in sign space, so
    # MediaPipe's wrist offset is carried into the rig), fingertips 0.117 -> 0.167
    assert back["body"]["median"] < 0.04 and back["wrists"]["median"] < 0.18
    assert back["fingertips"]["median"] < 0.2

def test_pose_file_is_holistic_and_reads_back_the_same(rendered) -> None:
    _, folder = rendered
    from pose_format import Pose
    pose = Pose.read((folder / "render.pose").read_bytes())
    assert [c.name for c in pose.header.components] == [
        "POSE_LANDMARKS", "FACE_LANDMARKS", "LEFT_HAND_LANDMARKS", "RIGHT_HAND_LANDMARKS",
        "POSE_WORLD_LANDMARKS"]
    assert (pose.header.dimensions.width, pose.header.dimensions.height) == (640, 480)
    assert pose.body.data.shape[:3] == (FRAMES, 1, 576) and pose.body.fps == 25.0
    calls: list[tuple[int, int]] = []
    direct = read_video(folder / "render.mp4", progress=lambda d, t: calls.append((d, t)))[0]
    assert calls == [(k, FRAMES) for k in range(1, FRAMES + 1)]
    again = read_pose(folder / "render.pose")[0]  # the same mapping from the written file
    assert np.array_equal(direct.mask, again.mask)
    assert np.abs(direct.joints - again.joints).max() < 1e-3
    hands = direct.meta["hand_detected"]
    assert set(hands) == {"left", "right", "both", "neither"}


def _write(path: Path, frames: list[np.ndarray], fourcc: str = "MJPG", fps: float = 25.0) -> Path:
    import cv2
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


def test_bad_videos_name_the_file(rendered, tmp_path: Path) -> None:
    import cv2
    _, folder = rendered
    frames = [cv2.imread(str(folder / f"frame_{k:04d}.png")) for k in range(FRAMES)]
    empty = _write(tmp_path / "empty_room.avi", [np.full((240, 320, 3), 60, np.uint8)] * 4)
    with pytest.raises(KeypointError, match="empty_room.avi: no person found in any of its 4"):
        load_keypoints(empty)
    clip = _write(tmp_path / "clip.avi", frames)
    data = clip.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(KeypointError, match=r"cut.avi: truncated or corrupt video: the header "
                                            rf"says {FRAMES} frames, only \d could be decoded"):
        load_keypoints(cut)
    codec = tmp_path / "codec.avi"
    codec.write_bytes(data.replace(b"MJPG", b"XQ9Z"))
    with pytest.raises(KeypointError, match="codec.avi: cannot open the video .*'XQ9Z'"):
        load_keypoints(codec)
    mp4 = (folder / "render.mp4").read_bytes()
    half = tmp_path / "half.mp4"
    half.write_bytes(mp4[: len(mp4) // 2])  # the index (moov) is at the end: gone
    with pytest.raises(KeypointError, match="half.mp4: cannot open the video"):
        load_keypoints(half)
    noise = tmp_path / "noise.mov"
    noise.write_bytes(np.random.default_rng(0).bytes(40000))
    with pytest.raises(KeypointError, match="noise.mov: cannot open the video"):
        load_keypoints(noise)
    (tmp_path / "nothing.mp4").write_bytes(b"")
    with pytest.raises(KeypointError, match="nothing.mp4: the file is empty"):
        load_keypoints(tmp_path / "nothing.mp4")


def test_missing_mediapipe_says_what_to_install(rendered, monkeypatch) -> None:
    _, folder = rendered
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe -> ImportError
    monkeypatch.setitem(sys.modules, "mediapipe.python", None)
    monkeypatch.setitem(sys.modules, "mediapipe.python.solutions", None)
    with pytest.raises(KeypointError, match=r"render.mp4: video import needs MediaPipe 0\.10\.21"
                                            r".*-m pip install mediapipe==0\.10\.21"):
        read_video(folder / "render.mp4")


def test_operator_imports_and_a_bad_video_leaves_the_scene_alone(rendered, addon, tmp_path,
                                                                 shared_data):
    import bpy
    _, folder = rendered
    scene = bpy.context.scene
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00" * 5000)
    objects = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match="broken.mp4: cannot open the video"):
        bpy.ops.signgen.import_video(filepath=str(bad))
    assert set(bpy.data.objects.keys()) == objects and "signgen_keypoints" not in scene
    assert scene.signgen.keypoints_label == ""
    result = bpy.ops.signgen.import_video(filepath=str(folder / "render.mp4"),
                                          pose_folder=str(tmp_path))
    assert result == {'FINISHED'}
    assert (tmp_path / "render_holistic.pose").is_file()
    assert scene["signgen_keypoints"]["frames"] == FRAMES
    assert scene.signgen.keypoints_label.startswith("render.mp4 (6 frames")
    # landmark JSON goes through Import Keypoints (not mistaken for one OpenPose frame)
    hello = shared_data / "asl_signs_mediapipe" / "signs" / "hello.json"
    assert bpy.ops.signgen.import_keypoints(filepath=str(hello)) == {'FINISHED'}
    assert scene["signgen_keypoints"]["frames"] == 51


def test_batch_videos_and_a_lexicon_sentence(rendered, shared_data: Path, tmp_path: Path):
    from signgen.planner.lexicon_build import build_lexicon
    _, folder = rendered
    lexicon = tmp_path / "asl"
    build_lexicon(shared_data / "asl_signs_mediapipe" / "signs", lexicon, "ase")
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"RIFF" + b"\x00" * 3000)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "signgen_batch.py"), "--video",
         str(folder / "render.mp4"), str(bad), "--text", "hello mother, i need water now please",
         "--sign-language", "ase", "--lexicon", str(lexicon), "--lexicon",
         str(lexicon / "letters"), "--no-blend", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    summary = json.loads((out / "summary.json").read_text())
    assert proc.returncode == 1, proc.stderr[-3000:]  # one item failed, the others are done
    items = {i["id"]: i for i in summary["items"]}
    assert items["render"]["status"] == "ok" and (out / "render_holistic.pose").is_file()
    assert items["render"]["source_frames"] == FRAMES
    assert items["render"]["hand_detected"]["left"] >= 0.8
    assert isinstance(items["render"]["finger_depth_mirrored"], int)   # said for MediaPipe input
    assert items["bad"]["status"] == "failed" and "bad.avi" in items["bad"]["error"]
    text = items["text_001"]
    assert text["status"] == "ok" and "finger_depth_mirrored" not in text
    where = {p["text"]: (p["kind"], Path(p.get("source", "")).name) for p in text["plan"]}
    assert where == {"hello": ("lexicon", "hello.pose"), "mother": ("lexicon", "mother.pose"),
                     "i": ("generated", "generator"), "need": ("lexicon", "need.pose"),
                     "water": ("lexicon", "water.pose"), "now": ("lexicon", "now.pose"),
                     "please": ("lexicon", "please.pose")}


def test_lexicon_from_a_video(rendered, tmp_path: Path) -> None:
    import shutil
    from signgen.planner.lexicon import Lexicon
    from signgen.planner.lexicon_build import build_lexicon
    _, folder = rendered
    source = tmp_path / "videos"
    source.mkdir()
    shutil.copy(folder / "render.mp4", source / "wetter_morgen.mp4")
    summary = build_lexicon(source, tmp_path / "lex", "gsg", spoken_language="de")
    word = summary["per_word"][0]
    assert word["word"] == "wetter morgen" and word["status"] == "ok"
    assert word["frames"] == FRAMES and word["both_hands"] >= 0.8
    assert (tmp_path / "lex" / "holistic" / "wetter_morgen_holistic.pose").is_file()
    lexicon = Lexicon([tmp_path / "lex"])
    entry, used = lexicon.find_word("gsg", ["wetter", "morgen"])
    assert used == 2 and lexicon.clip(entry).num_frames == word["kept"][1] - word["kept"][0]


def test_mirrored_finger_depth_is_nearer_the_rendered_truth(shared_data: Path) -> None:
    """scripts/measure_finger_depth.py on the ASL letter E (fingers curled into the palm, 30
    frames): MediaPipe bends PIP / DIP joints backwards on the render; choosing their
    segments' depth (what the readers do) brings the hand nearer the posed rig's own fingers.
    Measured: 95 segment-frames mirrored, the 107 changed joint-frames' median error 45 -> 33
    deg (70 % nearer), mean bend error 51.1 -> 46.8 deg, none bent the wrong way (3.1 %
    before); the control (every segment mirrored) is far worse than the detector's points."""
    script = load_script("measure_finger_depth.py", "measure_finger_depth_test")
    report, _ = script.measure(str(shared_data.parent / "rigs" / "mpfb_game_engine.glb"),
                               str(shared_data / "asl_signs_mediapipe" / "signs" / "e.json"),
                               0, 30, 0, None)
    assert report["segments_mirrored"] >= 60
    changed = report["changed"]
    assert changed["nearer_truth_share"] >= 0.6
    assert changed["err_deg_median_mirrored"] < changed["err_deg_median_raw"] - 8
    raw, mirrored = report["raw"], report["mirrored"]
    assert mirrored["bend_err_deg_mean"] < raw["bend_err_deg_mean"] - 2.5
    assert mirrored["wrong_way_share"] < 0.5 * raw["wrong_way_share"]
    assert report["control_all_mirrored"]["bend_err_deg_mean"] > raw["bend_err_deg_mean"] + 10
