"""OpenPose JSON: one folder of `*_keypoints.json` frames = one clip.

Body BODY_25 (or COCO 18: the first 8 points are the same) and hand_left / hand_right (21
each, OpenPose order = ours). 2-D only: canonical X = x, Y = -y (image x right, y down, the
signer facing the camera so image right is the signer's left), Z = 0, and meta `is_2d: True`.
Zeros with confidence 0 mark missing points. OpenPose's hand_left is the person's left hand.
Where a hand is detected its wrist is also the arm's wrist (as for MediaPipe, see posefile).
JSON carries no frame rate: `fps` defaults to 25 and meta says `fps_assumed`.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..sequence import KeypointError, KeypointSequence
from ..skeleton import HAND_SIZE, HAND_START, JOINT_INDEX, NUM_JOINTS, SIDES
from ._common import build_sequence

BODY_POINTS = 8  # nose, neck, R shoulder/elbow/wrist, L shoulder/elbow/wrist in BODY_25 and COCO
_FRAME_NUMBER = re.compile(r"(\d+)(?:_keypoints)?\.json$")


def _frame_files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise KeypointError(f"{folder}: not a folder of OpenPose JSON frames")
    files = [p for p in folder.iterdir() if p.suffix == ".json"]
    if not files:
        raise KeypointError(f"{folder}: no .json frames in the folder")

    def number(path: Path) -> tuple[int, str]:
        match = _FRAME_NUMBER.search(path.name)
        return (int(match.group(1)) if match else -1, path.name)

    return sorted(files, key=number)


def _points(person: dict, key: str, count: int, path: Path) -> np.ndarray:
    """(count, 3) x, y, confidence of one keypoint list; zeros when it is absent or empty."""
    values = person.get(key)
    if values is None or len(values) == 0:
        return np.zeros((count, 3))
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise KeypointError(f"{path}: {key} holds values that are not numbers") from exc
    if array.ndim != 1 or array.size % 3 or array.size // 3 < count:
        raise KeypointError(f"{path}: {key} has {array.size} values, expected at least "
                            f"{count} x 3 (x, y, confidence)")
    return array.reshape(-1, 3)[:count]


def _read_frame(path: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """(50, 3) canonical joints, (50,) confidence and the number of people in one frame."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise KeypointError(f"{path}: not readable JSON ({exc})") from exc
    if not isinstance(data, dict) or not isinstance(data.get("people"), list):
        raise KeypointError(f"{path}: no 'people' list, not an OpenPose keypoint file")
    joints = np.zeros((NUM_JOINTS, 3))
    conf = np.zeros(NUM_JOINTS)
    people = data["people"]
    if not people:
        return joints, conf, 0
    bodies = [_points(p, "pose_keypoints_2d", BODY_POINTS, path) for p in people]
    best = int(np.argmax([b[:, 2].sum() for b in bodies]))  # the most confidently seen person
    person, body = people[best], bodies[best]
    joints[:BODY_POINTS, :2], conf[:BODY_POINTS] = body[:, :2], body[:, 2]
    for side in SIDES:
        hand = _points(person, f"hand_{side}_keypoints_2d", HAND_SIZE, path)
        start = HAND_START[side]
        joints[start:start + HAND_SIZE, :2], conf[start:start + HAND_SIZE] = hand[:, :2], hand[:, 2]
        if hand[0, 2] > 0:  # the hand detector's wrist is the arm's wrist too
            wrist = JOINT_INDEX[f"{side}_wrist"]
            joints[wrist, :2] = hand[0, :2]
            conf[wrist] = max(conf[wrist], hand[0, 2])
    # Exact zeros are OpenPose's "not detected", whatever confidence came with them.
    conf[(joints[:, :2] == 0).all(axis=1)] = 0.0
    joints[:, 1] *= -1.0  # y down -> up
    return joints, conf, len(people)


def _find_text(folder: Path) -> dict[str, Any]:
    """Sentence of a clip from a `SPLIT.files` / `SPLIT.text` pair in a folder above it."""
    clip = folder.name
    for parent in list(folder.parents)[:5]:
        for files in sorted(parent.glob("*.files")):
            text_file = files.with_suffix(".text")
            if not text_file.exists():
                continue
            names = [n.strip() for n in files.read_text(encoding="utf-8").splitlines()]
            if clip in names:
                texts = text_file.read_text(encoding="utf-8").splitlines()
                row = names.index(clip)
                if row < len(texts):
                    return {"text": texts[row].strip(), "split": files.stem,
                            "text_source": str(text_file)}
    return {}


def read_openpose_folder(folder: str | Path, *, normalise: bool = True,
                         fps: float | None = None) -> list[KeypointSequence]:
    """One clip (a folder of per-frame JSON files) as a canonical 2-D sequence."""
    folder = Path(folder)
    files = _frame_files(folder)
    frames = [_read_frame(p) for p in files]
    joints = np.stack([f[0] for f in frames])
    conf = np.stack([f[1] for f in frames])
    people = [f[2] for f in frames]
    found = _find_text(folder)
    meta: dict[str, Any] = {
        "is_2d": True, "id": folder.name, "layout": "openpose_body25_hands",
        "fps_assumed": fps is None, "frames_without_person": int(sum(p == 0 for p in people)),
        "max_people": int(max(people)),
    }
    if "how2sign" in str(folder).lower():
        meta["dataset"] = "how2sign"
    if found:
        meta["split"] = found["split"]
        meta["text_source"] = found["text_source"]
    return [build_sequence(joints, conf, fps=25.0 if fps is None else fps, source=folder,
                           fmt="openpose_json", normalise=normalise,
                           text=found.get("text", ""), meta=meta)]
