"""OpenPose JSON folders on the real How2Sign clips."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io.openpose import read_openpose_folder
from signgen.core.sequence import KeypointError
from signgen.core.skeleton import (HAND_START, L_ELBOW, L_SHOULDER, L_WRIST, NECK, NOSE, R_ELBOW,
                                   R_SHOULDER, R_WRIST)


@pytest.fixture(scope="module")
def clips(shared_data: Path) -> list[Path]:
    found = sorted((shared_data / "how2sign_openpose" / "clips" / "dev" / "json").iterdir())
    assert len(found) == 5
    return found


def test_shapes_text_and_2d(clips: list[Path], shared_data: Path) -> None:
    names = (shared_data / "how2sign_openpose" / "dev.files").read_text().splitlines()
    texts = (shared_data / "how2sign_openpose" / "dev.text").read_text().splitlines()
    total = 0
    for clip in clips:
        seq = read_openpose_folder(clip)[0]
        frames = len(list(clip.glob("*.json")))
        assert seq.joints.shape == (frames, 50, 3)
        assert seq.meta["is_2d"] is True and np.all(seq.joints[..., 2] == 0)
        assert seq.text == texts[names.index(clip.name)].strip() and seq.text
        assert seq.meta["dataset"] == "how2sign" and seq.meta["split"] == "dev"
        assert seq.meta["fps_assumed"] is True
        total += frames
    assert total == 684  # DATA.md


def test_anatomy(clips: list[Path]) -> None:
    for clip in clips:
        seq = read_openpose_folder(clip, normalise=False)[0]
        j, m = seq.joints, seq.mask
        assert (j[m[:, L_SHOULDER], L_SHOULDER, 0] > j[m[:, L_SHOULDER], NECK, 0]).all()
        assert (j[m[:, R_SHOULDER], R_SHOULDER, 0] < j[m[:, R_SHOULDER], NECK, 0]).all()
        assert (j[m[:, NOSE], NOSE, 1] > j[m[:, NOSE], NECK, 1]).all()
        for elbow, shoulder in ((L_ELBOW, L_SHOULDER), (R_ELBOW, R_SHOULDER)):
            both = m[:, elbow] & m[:, shoulder]
            assert (j[both, elbow, 1] < j[both, shoulder, 1]).mean() > 0.9
        for side, wrist in (("left", L_WRIST), ("right", R_WRIST)):
            seen = m[:, HAND_START[side]]
            assert seen.any()
            np.testing.assert_allclose(j[seen, HAND_START[side]], j[seen, wrist])


def test_hand_left_is_the_persons_left(clips: list[Path]) -> None:
    """In the raw JSON, hand_left's wrist is nearer the body's LWrist (7) than RWrist (4)."""
    nearer = []
    for path in sorted(clips[0].glob("*.json"))[::5]:
        person = json.loads(path.read_text())["people"][0]
        body = np.array(person["pose_keypoints_2d"]).reshape(-1, 3)
        hand = np.array(person["hand_left_keypoints_2d"]).reshape(-1, 3)
        if hand[0, 2] > 0.3 and body[4, 2] > 0.3 and body[7, 2] > 0.3:
            nearer.append(np.linalg.norm(hand[0, :2] - body[7, :2])
                          < np.linalg.norm(hand[0, :2] - body[4, :2]))
    assert len(nearer) >= 10 and np.mean(nearer) > 0.9


def test_zeros_are_missing(clips: list[Path], tmp_path: Path) -> None:
    folder = tmp_path / "clip"
    shutil.copytree(clips[4], folder)
    frames = sorted(folder.glob("*.json"))
    data = json.loads(frames[3].read_text())
    hand = data["people"][0]["hand_right_keypoints_2d"]
    data["people"][0]["hand_right_keypoints_2d"] = [0.0] * len(hand)
    frames[3].write_text(json.dumps(data))
    data = json.loads(frames[5].read_text())
    data["people"] = []
    frames[5].write_text(json.dumps(data))
    seq = read_openpose_folder(folder)[0]
    right = slice(HAND_START["right"], HAND_START["right"] + 21)
    assert not seq.mask[3, right].any() and seq.mask[4, right].any()
    assert not seq.mask[5].any() and seq.meta["frames_without_person"] == 1


def test_bad_folders(clips: list[Path], tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(KeypointError, match="no .json frames"):
        read_openpose_folder(empty)
    broken = tmp_path / "broken"
    shutil.copytree(clips[4], broken)
    frame = sorted(broken.glob("*.json"))[10]
    frame.write_text(frame.read_text()[:100])
    with pytest.raises(KeypointError) as info:
        read_openpose_folder(broken)
    assert frame.name in str(info.value)
    short = tmp_path / "short"
    shutil.copytree(clips[4], short)
    frame = sorted(short.glob("*.json"))[0]
    data = json.loads(frame.read_text())
    data["people"][0]["pose_keypoints_2d"] = data["people"][0]["pose_keypoints_2d"][:10]
    frame.write_text(json.dumps(data))
    with pytest.raises(KeypointError, match="pose_keypoints_2d has 10 values"):
        read_openpose_folder(short)
    nan = tmp_path / "nan"
    shutil.copytree(clips[4], nan)
    frame = sorted(nan.glob("*.json"))[2]
    data = json.loads(frame.read_text())
    data["people"][0]["pose_keypoints_2d"][3] = float("nan")  # the neck's x, confidence kept
    frame.write_text(json.dumps(data))
    with pytest.raises(KeypointError, match="NaN"):
        read_openpose_folder(nan)
