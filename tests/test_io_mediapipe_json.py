"""MediaPipe landmark JSON (asl_signs_mediapipe layout): mapping, masks, handedness, bad files."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import detect_format, load_keypoints
from signgen.core.io.mediapipe_json import POSE_POINTS, read_landmark_json
from signgen.core.sequence import KeypointError
from signgen.core.skeleton import HAND_START, L_SHOULDER, L_WRIST, NECK, NOSE, R_SHOULDER, R_WRIST

ASL = "asl_signs_mediapipe/signs"


def _raw(shared_data: Path, sign: str) -> dict:
    return json.loads((shared_data / ASL / f"{sign}.json").read_text())


def test_hello_maps_like_the_pose_reader(shared_data: Path) -> None:
    path = shared_data / ASL / "hello.json"
    assert detect_format(path) == "mediapipe_json"
    seq = load_keypoints(path, fill_gaps=False)[0]
    raw = _raw(shared_data, "hello")
    assert seq.num_frames == len(raw["frames"]) == 51
    assert seq.fps == pytest.approx(29.97)
    assert seq.text == "hello" and seq.meta["category"] == "common"
    assert seq.meta["aspect_assumed"] is True  # the set says nothing about its frame size
    # canonical frame: neck at the origin, shoulder width 1, left shoulder at +X, nose up
    assert np.allclose(seq.joints[:, NECK], 0.0, atol=1e-5)
    width = np.linalg.norm(seq.joints[:, L_SHOULDER] - seq.joints[:, R_SHOULDER], axis=-1)
    assert np.median(width) == pytest.approx(1.0, abs=1e-4)
    assert (seq.joints[:, L_SHOULDER, 0] > 0).all() and (seq.joints[:, NOSE, 1] > 0.3).all()
    # hello is signed by the right hand only: the left hand stays masked in every frame
    assert seq.meta["hand_detected"] == {"left": 0.0, "right": 1.0}
    left = slice(HAND_START["left"], HAND_START["left"] + 21)
    assert (seq.confidence[:, left] == 0).all() and (seq.joints[:, left] == 0).all()
    # the right hand is rooted at the arm's wrist, and raised near the head (a salute)
    assert np.allclose(seq.joints[:, HAND_START["right"]], seq.joints[:, R_WRIST], atol=1e-6)
    assert np.median(seq.joints[:, R_WRIST, 1]) > 0.0


def test_unnormalised_keeps_pixels_and_ratio(shared_data: Path) -> None:
    path = shared_data / ASL / "mother.json"
    raw = _raw(shared_data, "mother")
    wide = read_landmark_json(path, normalise=False)[0]
    square = read_landmark_json(path, normalise=False, aspect=1.0)[0]
    x = raw["frames"][0]["pose"][POSE_POINTS.index("LEFT_SHOULDER")][0]
    assert wide.joints[0, L_SHOULDER, 0] == pytest.approx(x * 1920, rel=1e-5)
    assert square.joints[0, L_SHOULDER, 0] == pytest.approx(x * 1080, rel=1e-5)
    assert wide.meta["aspect_assumed"] and not square.meta["aspect_assumed"]


def test_every_asl_sign_reads_and_masks_missing_hands(shared_data: Path) -> None:
    missing = slots = 0
    for path in sorted((shared_data / ASL).glob("*.json")):
        raw = json.loads(path.read_text())
        seq = load_keypoints(path, fill_gaps=False)[0]
        for side, key in (("left", "left_hand"), ("right", "right_hand")):
            absent = np.array([f[key] is None or f[key][0] is None for f in raw["frames"]])
            missing += int(absent.sum())
            slots += absent.size
        for side in ("left", "right"):
            root = HAND_START[side]
            seen = seq.confidence[:, root] > 0
            assert (seq.confidence[~seen, root:root + 21] == 0).all()
    # DATA.md: hands are missing in 39 % of the hand slots; the reader masks exactly those
    assert missing / slots == pytest.approx(0.39, abs=0.01)


def test_handedness_is_checked_against_the_body(shared_data: Path, tmp_path: Path) -> None:
    # "why": the detector called the right hand "left" in some frames (it sits at the right
    # arm's wrist); those frames are relabelled and the hand keeps to the right arm
    seq = load_keypoints(shared_data / ASL / "why.json", fill_gaps=False)[0]
    assert seq.meta["hands_relabelled_frames"] == 20
    right = seq.confidence[:, HAND_START["right"]] > 0
    assert right.all()
    # a file whose labels are mirrored everywhere is swapped back as a whole
    raw = _raw(shared_data, "hello")
    for frame in raw["frames"]:
        frame["left_hand"], frame["right_hand"] = frame["right_hand"], frame["left_hand"]
    path = tmp_path / "hello.json"
    path.write_text(json.dumps(raw))
    mirrored = load_keypoints(path, fill_gaps=False)[0]
    assert "labels mirrored" in mirrored.meta["hands_swapped"]
    original = load_keypoints(shared_data / ASL / "hello.json", fill_gaps=False)[0]
    assert np.allclose(mirrored.joints, original.joints, atol=1e-5)


def test_bare_frame_list_and_whole_null_parts(tmp_path: Path, shared_data: Path) -> None:
    raw = _raw(shared_data, "water")
    frames = raw["frames"][:10]
    for frame in frames:
        frame["left_hand"] = None
        frame["face"] = None
    path = tmp_path / "water_frames.json"
    path.write_text(json.dumps(frames))
    seq = load_keypoints(path, fill_gaps=False)[0]
    assert seq.num_frames == 10 and seq.meta["fps_assumed"]
    assert (seq.confidence[:, HAND_START["left"]:HAND_START["left"] + 21] == 0).all()


@pytest.mark.parametrize("change, message", [
    (lambda d: d["frames"][3].__setitem__("pose", d["frames"][3]["pose"][:20]),
     "frame 3: 'pose' has 20 points, expected 33"),
    (lambda d: d["frames"][2].__setitem__("right_hand", [[0.1, 0.2]] * 5),
     "frame 2: 'right_hand' has 5 points"),
    (lambda d: d["frames"][1]["pose"].__setitem__(0, ["a", 1, 2]), "frame 1: 'pose' point 0"),
    (lambda d: d["frames"][0]["pose"].__setitem__(4, [float("nan"), 1.0, 0.0]), "NaN"),
    (lambda d: d.__setitem__("frames", []), "no frames"),
    (lambda d: d.__setitem__("frames", {"0": 1}), "no 'frames' list"),
    (lambda d: d["frames"].__setitem__(0, [1, 2, 3]), "frame 0: a frame must be an object"),
    (lambda d: d.__setitem__("fps", -3), "fps must be a positive number"),
])
def test_wrong_shapes_name_the_file(tmp_path: Path, shared_data: Path, change, message) -> None:
    raw = _raw(shared_data, "hello")
    raw["frames"] = raw["frames"][:6]
    change(raw)
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(KeypointError) as info:
        load_keypoints(path)
    assert str(path) in str(info.value) and message in str(info.value)


def test_truncated_json_and_openpose_frame(tmp_path: Path, shared_data: Path) -> None:
    text = (shared_data / ASL / "hello.json").read_text()
    cut = tmp_path / "cut.json"
    cut.write_text(text[: len(text) // 2])
    with pytest.raises(KeypointError, match="cut.json: not readable JSON"):
        load_keypoints(cut)
    openpose = tmp_path / "frame_keypoints.json"
    openpose.write_text(json.dumps({"version": 1.3, "people": []}))
    with pytest.raises(KeypointError, match="one OpenPose frame"):
        load_keypoints(openpose)
