"""Keypoint file I/O: every reader returns canonical-frame `KeypointSequence`s.

`load_keypoints` picks the reader from the path; `save_keypoints` the writer from the suffix.
Formats and frame conventions: docs/io.md.
"""
from __future__ import annotations

from pathlib import Path

from ..cleaning import fill_gaps as _fill_gaps
from ..cleaning import resample as _resample
from ..sequence import KeypointError, KeypointSequence
from .bvh import read_bvh, write_bvh
from .mediapipe_json import looks_like_landmark_json, read_landmark_json
from .npz import read_npz, write_npz
from .openpose import read_openpose_folder
from .posefile import read_pose, write_pose
from .skels import read_skels
from .video import VIDEO_SUFFIXES, read_video

__all__ = ["load_keypoints", "save_keypoints", "detect_format", "read_skels", "read_pose",
           "write_pose", "read_openpose_folder", "read_npz", "write_npz", "read_bvh",
           "write_bvh", "read_landmark_json", "read_video", "KeypointError", "READERS", "WRITERS"]

READERS = {"pt_skels": read_skels, "pose": read_pose, "openpose_json": read_openpose_folder,
           "npz": read_npz, "bvh": read_bvh, "mediapipe_json": read_landmark_json,
           "video": read_video}
# Readers of one camera's hand landmarks (MediaPipe), whose finger depth is chosen on load.
MONOCULAR_FORMATS = ("pose", "mediapipe_json", "video")
WRITERS = {".pose": write_pose, ".npz": write_npz, ".bvh": write_bvh}


def detect_format(path: str | Path) -> str:
    """Which reader a path needs: pt_skels, pose, openpose_json, mediapipe_json, video, npz
    or bvh."""
    path = Path(path)
    if path.is_dir():
        if any(p.suffix == ".json" for p in path.iterdir()):
            return "openpose_json"
        raise KeypointError(f"{path}: a folder without OpenPose .json frames")
    suffix = path.suffix.lower()
    if suffix == ".skels" or (not path.exists() and path.with_name(path.name + ".skels").exists()):
        return "pt_skels"
    if not path.exists():
        raise KeypointError(f"{path}: no such file or folder")
    by_suffix = {".pose": "pose", ".npz": "npz", ".bvh": "bvh"}
    if suffix in by_suffix:
        return by_suffix[suffix]
    if suffix in VIDEO_SUFFIXES:
        return "video"
    if suffix == ".json":
        if looks_like_landmark_json(path):
            return "mediapipe_json"
        raise KeypointError(f"{path}: one OpenPose frame; pass the folder of the clip's frames")
    raise KeypointError(f"{path}: unknown keypoint format {suffix or '(no suffix)'}; supported: "
                        ".skels (or a PT split prefix), .pose, .npz, .bvh, MediaPipe landmark "
                        ".json, an OpenPose JSON folder, a video ("
                        f"{', '.join(VIDEO_SUFFIXES)})")


def _gap_meta(report) -> dict:
    return {"max_gap_frames": report.max_gap_frames, "filled": len(report.filled),
            "unfilled": [[g.joint, g.start, g.end, g.reason] for g in report.long_gaps]}


def load_keypoints(path: str | Path, *, normalise: bool = True, fill_gaps: bool = True,
                   max_gap_frames: int = 10, fps: float | None = None,
                   finger_depth: bool = True, **reader_options) -> list[KeypointSequence]:
    """Every sequence in a keypoint file or OpenPose folder, in the canonical frame.

    normalise: neck origin, shoulder width 1, facing +Z (core.cleaning.normalise).
    fill_gaps: interpolate missing runs up to `max_gap_frames`; longer ones stay missing and
               are listed in meta["gaps"]["unfilled"] as [joint, start, end, reason].
    fps:       resample to this rate (None keeps the file's).
    finger_depth: on monocular hand data (MediaPipe .pose, landmark JSON, video), choose each
               finger segment's depth (the detector's or its mirror image) that keeps the
               joints in range and steady (core.finger_depth); meta["finger_depth_mirrored"]
               counts the mirrored segment-frames.
    reader_options: passed to the reader (video: progress, pose_out; landmark JSON: aspect).
    Raises KeypointError naming the file and the problem; never returns a partial load.
    """
    fmt = detect_format(path)
    if fmt in MONOCULAR_FORMATS:
        reader_options["finger_depth"] = finger_depth
    sequences = READERS[fmt](path, normalise=normalise, **reader_options)
    out: list[KeypointSequence] = []
    for seq in sequences:
        if fill_gaps:
            seq, report = _fill_gaps(seq, max_gap_frames=max_gap_frames)
            seq.meta["gaps"] = _gap_meta(report)
        if fps is not None:
            seq = _resample(seq, fps)
        out.append(seq)
    return out


def save_keypoints(seq: KeypointSequence, path: str | Path) -> Path:
    """Write one sequence by suffix: .pose (pose-format), .npz (SignGen), .bvh."""
    path = Path(path)
    writer = WRITERS.get(path.suffix.lower())
    if writer is None:
        raise KeypointError(f"{path}: cannot write {path.suffix or 'a file without suffix'}; "
                            f"supported: {', '.join(WRITERS)}")
    return writer(seq, path)
