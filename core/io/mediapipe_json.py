"""MediaPipe Holistic landmarks stored as JSON, one sign a file (the layout of the shared
`asl_signs_mediapipe` set): {"sign", "fps", "frames": [{"pose": 33 x [x, y, z],
"left_hand" / "right_hand": 21 x [x, y, z] or null, "face": [...]}]}, x and y in 0..1 of the
image, z MediaPipe's relative depth (x's scale). A null hand (not detected) is masked, never
invented. x and y are fractions of the image's width and height, so y is put into width units
with the image aspect (width / height), which the files do not store: 16:9 by default, the
value with which the signers' nose sits 0.57 shoulder widths above the shoulder line (adult
proportions, 0.55-0.6) instead of 1.0.
Mapped to canonical axes exactly as `.pose` MediaPipe files are (posefile._from_mediapipe).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..sequence import KeypointError, KeypointSequence
from ._common import build_sequence, require_file
from .posefile import MP_HAND, MP_HAND_POINTS, POSE, _from_mediapipe, _Points

# MediaPipe Pose landmark indices of the points the 50-joint layout uses.
_POSE_POINTS = {"NOSE": 0, "LEFT_SHOULDER": 11, "RIGHT_SHOULDER": 12, "LEFT_ELBOW": 13,
                "RIGHT_ELBOW": 14, "LEFT_WRIST": 15, "RIGHT_WRIST": 16}
MAX_BYTES = 64 * 1024 * 1024


class _JsonPoints(_Points):
    """_Points over arrays read from JSON (no pose-format header)."""

    def __init__(self, xyz: np.ndarray, conf: np.ndarray, names: list[tuple[str, str]], path: Path):
        self.path = path
        self.xyz, self.conf, self.dims = xyz, conf, 3
        self.index = {key: i for i, key in enumerate(names)}
        self.components = {}
        for comp, point in names:
            self.components.setdefault(comp, []).append(point)


def _points(frames: list, key: str, count: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    xyz = np.zeros((len(frames), count, 3))
    seen = np.zeros((len(frames), count))
    for t, frame in enumerate(frames):
        pts = frame.get(key) if isinstance(frame, dict) else None
        if pts is None:
            continue
        if not isinstance(pts, list) or len(pts) < count:
            raise KeypointError(f"{path}: frame {t} {key!r} is not a list of {count} points")
        for k, p in enumerate(pts[:count]):       # a point is [x, y, z] or null
            if p is None:
                continue
            arr = np.asarray(p, dtype=np.float64)
            if arr.shape != (3,):
                raise KeypointError(f"{path}: frame {t} {key!r} point {k} is not [x, y, z]")
            if np.isfinite(arr).all():
                xyz[t, k], seen[t, k] = arr, 1.0
    return np.nan_to_num(xyz), seen


DEFAULT_ASPECT = 16 / 9


def read_mediapipe_json(path: str | Path, aspect: float = DEFAULT_ASPECT) -> list[KeypointSequence]:
    """One sign's JSON file as a canonical sequence (in a list, like every reader);
    `aspect`: the video's width / height."""
    path = Path(path)
    require_file(path)
    if path.stat().st_size > MAX_BYTES:
        raise KeypointError(f"{path}: larger than {MAX_BYTES} bytes")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        frames = data["frames"]
        fps = float(data.get("fps", 30.0))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise KeypointError(f"{path}: not a MediaPipe landmark JSON file ({exc})") from exc
    if not isinstance(frames, list) or not frames:
        raise KeypointError(f"{path}: no frames")
    if not (np.isfinite(fps) and fps > 0):
        raise KeypointError(f"{path}: fps {fps}")
    pose_xyz, pose_seen = _points(frames, "pose", 33, path)
    parts, confs, names = [], [], []
    for name, i in _POSE_POINTS.items():
        parts.append(pose_xyz[:, i])
        confs.append(pose_seen[:, i])
        names.append((POSE, name))
    for side, key in (("left", "left_hand"), ("right", "right_hand")):
        xyz, seen = _points(frames, key, 21, path)
        for k, point in enumerate(MP_HAND_POINTS):
            parts.append(xyz[:, k])
            confs.append(seen[:, k])
            names.append((MP_HAND[side], point))
    xyz = np.stack(parts, axis=1)
    xyz[..., 1] /= aspect                  # y: fraction of the height -> width units
    points = _JsonPoints(xyz, np.stack(confs, axis=1), names, path)
    joints, conf, info = _from_mediapipe(points, width=1.0)
    meta = {"id": str(data.get("sign", path.stem)), "layout": "mediapipe_json", **info}
    return [build_sequence(joints, conf, fps=round(fps, 3), source=path, fmt="mediapipe_json",
                           normalise=True, text=str(data.get("sign", "")), meta=meta)]
