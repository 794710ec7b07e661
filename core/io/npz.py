"""SignGen's own `.npz`: joints, confidence, fps, text, gloss and meta (as JSON text).

Read with `np.load(allow_pickle=False)`: no pickled objects, so an untrusted file cannot run
code. Strings are stored as 0-d unicode arrays.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from ..sequence import KeypointError, KeypointSequence
from ._common import build_sequence, require_file

FORMAT_VERSION = 1
REQUIRED = ("joints", "confidence", "fps")


def write_npz(seq: KeypointSequence, path: str | Path) -> Path:
    """Write one sequence (compressed); meta must be JSON-serialisable."""
    path = Path(path)
    seq.validate()
    try:
        meta_json = json.dumps(seq.meta, ensure_ascii=False, default=str)
    except (TypeError, ValueError) as exc:
        raise KeypointError(f"{path}: meta is not JSON-serialisable ({exc})") from exc
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as handle:
        np.savez_compressed(handle, joints=seq.joints.astype(np.float32),
                            confidence=seq.confidence.astype(np.float32),
                            fps=np.float64(seq.fps), text=np.str_(seq.text),
                            gloss=np.str_(seq.gloss), meta=np.str_(meta_json),
                            version=np.int64(FORMAT_VERSION))
    return path


def read_npz(path: str | Path, *, normalise: bool = True) -> list[KeypointSequence]:
    """One sequence from a SignGen `.npz` (re-normalised unless normalise=False)."""
    path = Path(path)
    require_file(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            missing = [k for k in REQUIRED if k not in archive.files]
            if missing:
                raise KeypointError(f"{path}: not a SignGen .npz, missing {', '.join(missing)}")
            joints = np.array(archive["joints"])
            confidence = np.array(archive["confidence"])
            fps = float(archive["fps"])
            text = str(archive["text"]) if "text" in archive.files else ""
            gloss = str(archive["gloss"]) if "gloss" in archive.files else ""
            meta_text = str(archive["meta"]) if "meta" in archive.files else "{}"
    except KeypointError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise KeypointError(f"{path}: not a readable .npz ({type(exc).__name__}: {exc})") from exc
    if joints.ndim != 3 or joints.shape[1:] != (50, 3):
        raise KeypointError(f"{path}: joints have shape {joints.shape}, expected (T, 50, 3)")
    if confidence.shape != joints.shape[:2]:
        raise KeypointError(f"{path}: confidence shape {confidence.shape} does not match "
                            f"joints {joints.shape[:2]}")
    try:
        meta = json.loads(meta_text)
    except json.JSONDecodeError as exc:
        raise KeypointError(f"{path}: meta is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise KeypointError(f"{path}: meta is not a JSON object")
    if not (np.isfinite(confidence).all() and (confidence >= 0).all() and (confidence <= 1).all()):
        raise KeypointError(f"{path}: confidence values outside [0, 1] or not finite")
    # Where the data came from before it was written is kept; source/format describe this file.
    meta["written_from"] = {"source": meta.pop("source", None), "format": meta.pop("format", None)}
    return [build_sequence(joints, confidence, fps=fps, source=path, fmt="npz",
                           normalise=normalise, text=text, gloss=gloss, meta=meta)]
