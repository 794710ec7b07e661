"""MediaPipe Holistic landmark JSON (the layout of ../shared/data/asl_signs_mediapipe).

    {"sign": "hello", "fps": 29.97, "frames": [
        {"pose": [[x, y, z], ... 33], "left_hand": [... 21] | null, "right_hand": [... 21] | null,
         "face": [... 468, or a subset named by a metadata.json "face_indices"] | null}, ...]}

x, y are MediaPipe's normalised image coordinates (0..1 of the frame), z its relative depth
(image-width units). A missing part is `null`, or a list of `null` points; a point may carry a
4th value (visibility), used as its confidence. A bare list of frames is read too.

The points go through the same mapping as MediaPipe `.pose` files (`posefile.from_mediapipe`:
neck from the shoulders, hands rooted at the wrists, handedness checked against the body).
Normalised x and y are in different units (fractions of width and height), so they are scaled
to pixels of the frame: `width`/`height` from the file or a `metadata.json` beside it (or one
folder up) when given, else 1920x1080 is assumed (`meta["aspect_assumed"]`; pass `aspect=`).
Missing hands stay masked (confidence 0); nothing is invented.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..sequence import KeypointError, KeypointSequence
from .posefile import FACE, MP_HAND, MP_HAND_POINTS, POSE, NamedPoints, points_to_sequence
from ._common import require_file

# MediaPipe Pose's 33 landmarks, in order (mediapipe.solutions.pose.PoseLandmark).
POSE_POINTS: tuple[str, ...] = (
    "NOSE", "LEFT_EYE_INNER", "LEFT_EYE", "LEFT_EYE_OUTER", "RIGHT_EYE_INNER", "RIGHT_EYE",
    "RIGHT_EYE_OUTER", "LEFT_EAR", "RIGHT_EAR", "MOUTH_LEFT", "MOUTH_RIGHT", "LEFT_SHOULDER",
    "RIGHT_SHOULDER", "LEFT_ELBOW", "RIGHT_ELBOW", "LEFT_WRIST", "RIGHT_WRIST", "LEFT_PINKY",
    "RIGHT_PINKY", "LEFT_INDEX", "RIGHT_INDEX", "LEFT_THUMB", "RIGHT_THUMB", "LEFT_HIP",
    "RIGHT_HIP", "LEFT_KNEE", "RIGHT_KNEE", "LEFT_ANKLE", "RIGHT_ANKLE", "LEFT_HEEL",
    "RIGHT_HEEL", "LEFT_FOOT_INDEX", "RIGHT_FOOT_INDEX")
PARTS = {"pose": len(POSE_POINTS), "left_hand": 21, "right_hand": 21}
ASSUMED_SIZE = (1920, 1080)
DEFAULT_FPS = 30.0
_MAX_BYTES = 512 * 1024 * 1024


def looks_like_landmark_json(path: Path) -> bool:
    """Cheap sniff of the first bytes: landmark JSON names a pose/hand part, OpenPose 'people'."""
    try:
        with path.open("rb") as handle:
            head = handle.read(4096)
    except OSError:
        return False
    parts = (b'"frames"', b'"left_hand"', b'"right_hand"', b'"pose"')
    return any(p in head for p in parts) and b'"people"' not in head


def _metadata(path: Path) -> dict[str, Any]:
    """A `metadata.json` beside the file or one folder up (the ASL set keeps it above signs/)."""
    for folder in (path.parent, path.parent.parent):
        candidate = folder / "metadata.json"
        if candidate.is_file() and candidate != path:
            try:
                data = json.loads(candidate.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise KeypointError(f"{candidate}: unreadable metadata ({exc})") from exc
            return data if isinstance(data, dict) else {}
    return {}


def _part(frame: dict, name: str, size: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(size, 3) points and (size,) confidence of one part of one frame; zeros when null."""
    xyz = np.zeros((size, 3))
    conf = np.zeros(size)
    value = frame.get(name)
    if value is None:
        return xyz, conf
    if not isinstance(value, list) or len(value) != size:
        got = f"{len(value)} points" if isinstance(value, list) else type(value).__name__
        raise KeypointError(f"{where}: '{name}' has {got}, expected {size} points or null")
    for k, point in enumerate(value):
        if point is None:
            continue
        if (not isinstance(point, list) or not 2 <= len(point) <= 4
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in point)):
            raise KeypointError(f"{where}: '{name}' point {k} is {str(point)[:40]}, expected "
                                "[x, y, z] numbers or null")
        if not all(math.isfinite(v) for v in point):
            raise KeypointError(f"{where}: '{name}' point {k} has NaN or infinite values")
        xyz[k, :min(len(point), 3)] = point[:3]
        conf[k] = float(np.clip(point[3], 0.0, 1.0)) if len(point) == 4 else 1.0
    return xyz, conf


def read_landmark_json(path: str | Path, *, normalise: bool = True,
                       aspect: float | None = None, finger_depth: bool = True
                       ) -> list[KeypointSequence]:
    """One landmark JSON file as one canonical sequence (in a list, like every reader).

    aspect: the video's width / height when neither the file nor a metadata.json says it.
    finger_depth: core.finger_depth's choice of finger depth (points_to_sequence).
    Raises KeypointError naming the file (and frame) for anything malformed.
    """
    path = Path(path)
    require_file(path)
    if path.stat().st_size > _MAX_BYTES:
        raise KeypointError(f"{path}: larger than {_MAX_BYTES} bytes")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise KeypointError(f"{path}: not readable JSON ({exc})") from exc
    doc = data if isinstance(data, dict) else {}
    frames = data.get("frames") if isinstance(data, dict) else data
    if not isinstance(frames, list):
        raise KeypointError(f"{path}: no 'frames' list: not a MediaPipe landmark JSON file")
    if not frames:
        raise KeypointError(f"{path}: no frames")
    meta_file = _metadata(path)
    sign = str(doc.get("sign", path.stem))
    signs = meta_file.get("signs")
    info = signs.get(sign, {}) if isinstance(signs, dict) else {}

    face_names = _face_names(frames, meta_file, path)
    face_size = len(face_names)
    xyz = np.zeros((len(frames), len(POSE_POINTS) + 42 + face_size, 3))
    conf = np.zeros(xyz.shape[:2])
    for t, frame in enumerate(frames):
        where = f"{path} frame {t}"
        if not isinstance(frame, dict):
            raise KeypointError(f"{where}: a frame must be an object with pose/left_hand/"
                                f"right_hand/face, got {type(frame).__name__}")
        if not any(k in frame for k in ("pose", "left_hand", "right_hand")):
            raise KeypointError(f"{where}: no 'pose', 'left_hand' or 'right_hand' key")
        parts = [_part(frame, n, s, where) for n, s in PARTS.items()]
        if face_size:
            parts.append(_part(frame, "face", face_size, where))
        xyz[t] = np.concatenate([p[0] for p in parts])
        conf[t] = np.concatenate([p[1] for p in parts])

    width, height, assumed = _frame_size(doc, meta_file, aspect)
    xyz[..., 0] *= width
    xyz[..., 1] *= height
    components = [(POSE, list(POSE_POINTS)), (MP_HAND["left"], list(MP_HAND_POINTS)),
                  (MP_HAND["right"], list(MP_HAND_POINTS))]
    if face_size:
        components.append((FACE, face_names))
    points = NamedPoints(components, xyz, conf, path)
    fps, fps_assumed = _fps(doc, info, path)
    meta: dict[str, Any] = {"id": path.stem, "frame_size": [width, height],
                            "aspect_assumed": assumed, "fps_assumed": fps_assumed}
    if info.get("category"):
        meta["category"] = str(info["category"])
    meta["hand_detected"] = {side: round(float((conf[:, len(POSE_POINTS) + 21 * k] > 0).mean()), 4)
                             for k, side in enumerate(("left", "right"))}
    return [points_to_sequence(points, width=width, fps=fps, normalise=normalise,
                               text=sign.replace("_", " "), meta=meta, fmt="mediapipe_json",
                               finger_depth=finger_depth)]


def _face_names(frames: list, meta_file: dict, path: Path) -> list[str]:
    """Face-mesh indices of the file's face points: a full mesh is 0..N-1, a subset needs the
    metadata's `face_indices`. Unknown subsets are skipped (the nose comes from the pose)."""
    size = next((len(f["face"]) for f in frames
                 if isinstance(f, dict) and isinstance(f.get("face"), list)), 0)
    if size in (468, 478):
        return [str(i) for i in range(size)]
    indices = meta_file.get("face_indices")
    if size and isinstance(indices, list) and len(indices) == size:
        return [str(int(i)) for i in indices]
    return []


def _frame_size(doc: dict, meta_file: dict, aspect: float | None) -> tuple[float, float, bool]:
    for source in (doc, meta_file):
        w = source.get("width", source.get("image_width"))
        h = source.get("height", source.get("image_height"))
        if isinstance(w, (int, float)) and isinstance(h, (int, float)) and w > 0 and h > 0:
            return float(w), float(h), False
    if aspect is not None:
        if not (math.isfinite(aspect) and aspect > 0):
            raise KeypointError(f"aspect must be a positive width/height ratio, got {aspect}")
        return float(ASSUMED_SIZE[1] * aspect), float(ASSUMED_SIZE[1]), False
    return float(ASSUMED_SIZE[0]), float(ASSUMED_SIZE[1]), True


def _fps(doc: dict, info: dict, path: Path) -> tuple[float, bool]:
    for value in (doc.get("fps"), info.get("fps")):
        if value is not None:
            if not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise KeypointError(f"{path}: fps must be a positive number, got {value!r}")
            return float(value), False
    return DEFAULT_FPS, True
