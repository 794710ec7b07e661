"""Video in, UI-free: MediaPipe Holistic -> the 50-joint keypoints (+ a holistic `.pose` kept
beside the outputs). The Import Video operator and the batch's `--video` both call it."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

from ..core.io import load_keypoints
from ..core.sequence import KeypointError, KeypointSequence
from .errors import SignGenError


def holistic_pose_path(video: str, folder: str = "") -> Path:
    """Where the Holistic landmarks are kept: `<folder>/<video stem>_holistic.pose`."""
    return Path(folder or os.path.dirname(os.path.abspath(video))) / \
        f"{Path(video).stem}_holistic.pose"


def import_video_file(path: str, pose_out: str | Path | None,
                      progress: Callable[[float], None] | None = None) -> KeypointSequence:
    """The video's KeypointSequence (gaps up to 10 frames filled, longer ones left masked for the
    retarget's missing-data policy). KeypointError -> SignGenError naming the file."""
    if not path or not os.path.isfile(path):
        raise SignGenError(f"Video file not found: {path or '(none given)'}")

    def frames_done(done: int, total: int) -> None:
        if progress is not None and total:
            progress(min(done / total, 1.0))

    try:
        return load_keypoints(path, progress=frames_done, pose_out=pose_out)[0]
    except KeypointError as exc:
        raise SignGenError(str(exc)) from exc


def hands_summary(seq: Any) -> str:
    """The share of frames with each hand found, and how many finger segment-frames the
    importer gave the other depth (core.finger_depth), in words ('' when the reader gave
    none)."""
    share = seq.meta.get("hand_detected", {})
    if not share:
        return ""
    text = (f"hands found in {share['left']:.0%} (left) / {share['right']:.0%} (right) of the "
            f"frames; missing hands follow the retarget's gap policy")
    mirrored = int(seq.meta.get("finger_depth_mirrored", 0))
    if mirrored:
        text += (f"; {mirrored} finger segment-frames took the other depth the picture allows "
                 "(bent out of range as detected)")
    return text
