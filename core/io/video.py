"""Video in: MediaPipe Holistic (legacy solutions API, offline models inside the
mediapipe 0.10.21 wheel) -> the 50-joint KeypointSequence, and a pose-format `.pose` file.

The landmarks are laid out exactly as sign.mt's `pose_format.utils.holistic` writes them
(POSE_LANDMARKS 33, FACE_LANDMARKS 468, LEFT/RIGHT_HAND_LANDMARKS 21, POSE_WORLD_LANDMARKS 33;
x, y in pixels, z in image-width units), and mapped by the same code as MediaPipe `.pose` files
(`posefile.from_mediapipe`): neck from the shoulders, hands rooted at the wrists, x and y in
pixels of the real frame (so the aspect ratio is right), hand labels checked against the body.
The frame rate is the video's. A hand MediaPipe does not find stays masked (confidence 0); the
share of such frames is in `meta["hand_detected"]` for the retarget's missing-data policy.

mediapipe and cv2 are imported only here and only when a video is read: without them the
error says exactly what to install (inside Blender, into Blender's own Python).
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..sequence import KeypointError, KeypointSequence
from .mediapipe_json import POSE_POINTS
from .posefile import FACE, MP_HAND, MP_HAND_POINTS, POSE, NamedPoints, points_to_sequence
from ._common import require_file

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
MEDIAPIPE_REQUIREMENT = "mediapipe==0.10.21"
FACE_POINTS = 468
WORLD = "POSE_WORLD_LANDMARKS"
# Decoders disagree with container headers by a frame or two; more missing frames = truncated.
_TRUNCATION_SLACK = 2

Progress = Callable[[int, int], None]  # (frames done, frames expected or 0)


def install_hint() -> str:
    """The exact command that makes video import work in this Python (Blender's or a venv)."""
    return f'"{sys.executable}" -m pip install {MEDIAPIPE_REQUIREMENT}'


def _modules(path: Path) -> tuple[Any, Any]:
    try:
        import cv2
        from mediapipe.python.solutions import holistic
    except ImportError as exc:
        raise KeypointError(
            f"{path}: video import needs MediaPipe {MEDIAPIPE_REQUIREMENT.split('==')[1]} with "
            f"OpenCV (its legacy Holistic models ship inside that wheel; mediapipe 1.x has none), "
            f"which is not importable here ({exc}). Install it with: {install_hint()}") from exc
    return cv2, holistic


def _landmarks(result: Any, count: int, width: int, height: int, visibility: bool,
               pixels: bool = True) -> tuple[np.ndarray, np.ndarray]:
    xyz = np.zeros((count, 3))
    conf = np.zeros(count)
    if result is None:
        return xyz, conf
    points = list(result.landmark)[:count]
    scale = (width, height, 1.0) if pixels else (1.0, 1.0, 1.0)
    for k, p in enumerate(points):
        xyz[k] = (p.x * scale[0], p.y * scale[1], p.z)
        conf[k] = float(np.clip(p.visibility, 0.0, 1.0)) if visibility else 1.0
    return xyz, conf


def container_codec(path: Path) -> str | None:
    """The video codec FOURCC an AVI ('vids' stream header) or MP4/MOV ('stsd' entry) names,
    from its first and last MiB; None when neither is found. Only for error messages."""
    try:
        with path.open("rb") as handle:
            head = handle.read(1 << 20)
            size = handle.seek(0, 2)
            handle.seek(max(size - (1 << 20), 0))
            tail = handle.read()
    except OSError:
        return None
    for data in (head, tail):
        k = data.find(b"vids")
        if k >= 0 and len(data) >= k + 8:
            return data[k + 4:k + 8].decode("latin-1").strip("\0 ") or None
        k = data.find(b"stsd")
        if k >= 0 and len(data) >= k + 20:
            return data[k + 16:k + 20].decode("latin-1").strip("\0 ") or None
    return None


def run_holistic(path: str | Path, *, progress: Progress | None = None, max_frames: int = 0,
                 model_complexity: int = 1) -> dict[str, Any]:
    """Holistic on every frame: {"xyz": (T, 543+33, 3), "conf", "fps", "width", "height", ...}
    in pose-format's holistic point order. Raises KeypointError naming the file for videos
    that cannot be opened or decoded, are truncated, or show no person."""
    path = Path(path)
    require_file(path)
    cv2, holistic = _modules(path)
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        codec = container_codec(path)
        named = f"; the file names the codec {codec!r}" if codec else ""
        raise KeypointError(f"{path}: cannot open the video (corrupt, truncated, or a codec "
                            f"this OpenCV cannot decode{named})")
    try:
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        expected = max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0), 0)
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
        total = min(expected, max_frames) if max_frames > 0 and expected else (
            max_frames or expected)
        rows: list[tuple[np.ndarray, np.ndarray]] = []
        with holistic.Holistic(static_image_mode=False, model_complexity=model_complexity,
                               smooth_landmarks=True, refine_face_landmarks=False) as model:
            while not max_frames or len(rows) < max_frames:
                ok, frame = capture.read()
                if not ok or frame is None:
                    break
                height, width = frame.shape[:2]
                result = model.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
                parts = [_landmarks(result.pose_landmarks, 33, width, height, True),
                         _landmarks(result.face_landmarks, FACE_POINTS, width, height, False),
                         _landmarks(result.left_hand_landmarks, 21, width, height, False),
                         _landmarks(result.right_hand_landmarks, 21, width, height, False),
                         _landmarks(result.pose_world_landmarks, 33, width, height, True, False)]
                rows.append((np.concatenate([p[0] for p in parts]),
                             np.concatenate([p[1] for p in parts])))
                if progress is not None:
                    progress(len(rows), total)
    finally:
        capture.release()
    if not rows:
        raise KeypointError(f"{path}: no frame could be decoded (corrupt or truncated file, or "
                            "a codec this OpenCV cannot decode)")
    wanted = min(expected, max_frames) if max_frames > 0 else expected
    if wanted and len(rows) < wanted - _TRUNCATION_SLACK:
        raise KeypointError(f"{path}: truncated or corrupt video: the header says {expected} "
                            f"frames, only {len(rows)} could be decoded")
    xyz = np.stack([r[0] for r in rows])
    conf = np.stack([r[1] for r in rows])
    if not (conf[:, :33] > 0).any():
        raise KeypointError(f"{path}: no person found in any of its {len(rows)} frames")
    fps_assumed = not (np.isfinite(fps) and 1.0 <= fps <= 240.0)
    return {"xyz": xyz, "conf": conf, "fps": 25.0 if fps_assumed else fps,
            "fps_assumed": fps_assumed, "width": width, "height": height,
            "frames_expected": expected}


def _components() -> list[tuple[str, list[str]]]:
    return [(POSE, list(POSE_POINTS)), (FACE, [str(i) for i in range(FACE_POINTS)]),
            (MP_HAND["left"], list(MP_HAND_POINTS)), (MP_HAND["right"], list(MP_HAND_POINTS)),
            (WORLD, list(POSE_POINTS))]


def write_holistic_pose(raw: dict[str, Any], path: str | Path) -> Path:
    """The Holistic landmarks as a pose-format file in sign.mt's holistic layout (its own
    header from pose_format.utils.holistic), masked where nothing was detected."""
    from pose_format import Pose
    from pose_format.numpy.pose_body import NumPyPoseBody
    from pose_format.pose_header import PoseHeader, PoseHeaderDimensions
    from pose_format.utils.holistic import holistic_components

    path = Path(path)
    conf = raw["conf"].astype(np.float32)
    data = raw["xyz"].astype(np.float32)[:, None]
    mask = np.repeat((conf <= 0)[:, None, :, None], 3, axis=3)
    body = NumPyPoseBody(fps=float(raw["fps"]), data=np.ma.masked_array(data, mask=mask),
                         confidence=conf[:, None])
    header = PoseHeader(0.2, PoseHeaderDimensions(int(raw["width"]), int(raw["height"]), 1000),
                        holistic_components("XYZC"))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("wb") as handle:
        Pose(header, body).write(handle)
    tmp.replace(path)
    return path


def hand_detection(conf: np.ndarray) -> dict[str, float]:
    """Share of frames with the left, right, both and neither hand detected (holistic order)."""
    left = conf[:, 33 + FACE_POINTS] > 0
    right = conf[:, 33 + FACE_POINTS + 21] > 0
    return {"left": round(float(left.mean()), 4), "right": round(float(right.mean()), 4),
            "both": round(float((left & right).mean()), 4),
            "neither": round(float((~left & ~right).mean()), 4)}


def read_video(path: str | Path, *, normalise: bool = True, progress: Progress | None = None,
               pose_out: str | Path | None = None, max_frames: int = 0,
               model_complexity: int = 1, finger_depth: bool = True) -> list[KeypointSequence]:
    """A video as one canonical sequence (in a list, like every reader).

    pose_out: also write the Holistic landmarks there as a pose-format `.pose` (holistic
              layout, readable by sign.mt tools and by `read_pose`).
    meta: hand_detected (left/right/both/neither shares), frames, video_size, pose_file.
    finger_depth: core.finger_depth's choice of finger depth (points_to_sequence; the
              .pose keeps the detector's own points).
    """
    path = Path(path)
    raw = run_holistic(path, progress=progress, max_frames=max_frames,
                       model_complexity=model_complexity)
    points = NamedPoints(_components(), raw["xyz"], raw["conf"], path)
    meta: dict[str, Any] = {"id": path.stem, "video_size": [raw["width"], raw["height"]],
                            "fps_assumed": raw["fps_assumed"],
                            "frames_expected": raw["frames_expected"],
                            "hand_detected": hand_detection(raw["conf"])}
    if pose_out is not None:
        meta["pose_file"] = str(write_holistic_pose(raw, pose_out))
    return [points_to_sequence(points, width=float(raw["width"]), fps=float(raw["fps"]),
                               normalise=normalise, meta=meta, fmt="video",
                               finger_depth=finger_depth)]
