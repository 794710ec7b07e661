"""Progressive Transformers text files (`SPLIT.skels` + `.text`, `.gloss`, `.files`).

One sequence a line; a frame is 151 floats = 50 joints x (x, y, z) + a counter t/T, which is
dropped. Joint order is already the primal skeleton's. The PHOENIX14T PT data has x towards
the signer's right, y down and z forward (checked on the data: the right shoulder sits at +x,
the nose has smaller y than the neck, the hands have z > 0 in front of the body), so the
canonical frame (x left, y up, z forward) is (-x, -y, z).
"""
from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np

from ..sequence import KeypointError, KeypointSequence
from ..skeleton import NUM_JOINTS
from ._common import build_sequence, require_file

FLOATS_PER_FRAME = NUM_JOINTS * 3 + 1
PT_TO_CANONICAL = np.array([-1.0, -1.0, 1.0])
SIDECARS = ("text", "gloss", "files")


def skels_path(path: str | Path) -> Path:
    """The `.skels` file for a path to it or for its split prefix (`.../train`)."""
    path = Path(path)
    if path.suffix == ".skels":
        return path
    candidate = path.with_name(path.name + ".skels")
    if candidate.exists():
        return candidate
    raise KeypointError(f"{path}: neither a .skels file nor the prefix of one "
                        f"({candidate.name} not found)")


def _read_lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise KeypointError(f"{path}: not UTF-8 text ({exc.reason})") from exc
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the final newline
    return lines


def _parse_line(line: str, path: Path, number: int) -> np.ndarray:
    """(T, 150) floats of one line, counter dropped; KeypointError on anything malformed."""
    if not line.strip():
        raise KeypointError(f"{path}: line {number} is empty")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # fromstring only warns when it stops at garbage
        try:
            values = np.fromstring(line, dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError) as exc:
            raise KeypointError(f"{path}: line {number} holds text that is not a number") from exc
    if values.size % FLOATS_PER_FRAME:
        raise KeypointError(
            f"{path}: line {number} has {values.size} numbers, not a multiple of "
            f"{FLOATS_PER_FRAME} (50 joints x 3 + counter): truncated or not the PT 50-joint "
            "layout")
    frames = values.reshape(-1, FLOATS_PER_FRAME)
    if not np.isfinite(frames).all():
        raise KeypointError(f"{path}: line {number} contains NaN or infinite values")
    counter = frames[:, -1]
    if (counter < -1e-6).any() or (counter > 1 + 1e-6).any() or (np.diff(counter) < -1e-6).any():
        raise KeypointError(f"{path}: line {number}: the per-frame counter is not an increasing "
                            "t/T in [0, 1], so the frames are not 151-float PT frames")
    return frames[:, :-1]


def _signers(skels: Path, dataset: str, split: str) -> dict[str, str]:
    """name -> signer from an annotation table `annotations/DATASET.SPLIT.tsv` (columns
    `name`, `signer`) beside or one folder above the split, as the shared data has it."""
    for folder in (skels.parent, skels.parent.parent):
        table = folder / "annotations" / f"{dataset}.{split}.tsv"
        if not table.exists():
            continue
        with table.open(encoding="utf-8", newline="") as handle:
            rows = csv.DictReader(handle, delimiter="\t")
            if not rows.fieldnames or not {"name", "signer"} <= set(rows.fieldnames):
                return {}
            return {row["name"]: row["signer"] for row in rows if row.get("name")}
    return {}


def read_skels(path: str | Path, *, normalise: bool = True, dataset: str = "phoenix14t",
               fps: float = 25.0) -> list[KeypointSequence]:
    """Every sequence of a PT split, in canonical axes, with text, gloss and id from the
    sidecar files when they exist (they must then have one line per sequence), and the
    signer from an annotation table when one is found (see `_signers`)."""
    skels = skels_path(path)
    require_file(skels)
    lines = _read_lines(skels)
    if not lines:
        raise KeypointError(f"{skels}: the file holds no sequences")
    sidecars: dict[str, list[str]] = {}
    for kind in SIDECARS:
        side = skels.with_suffix("." + kind)
        if side.exists():
            side_lines = _read_lines(side)
            if len(side_lines) != len(lines):
                raise KeypointError(f"{side}: {len(side_lines)} lines but {skels.name} has "
                                    f"{len(lines)} sequences")
            sidecars[kind] = [s.strip() for s in side_lines]
    split = skels.stem
    signers = _signers(skels, dataset, split) if "files" in sidecars else {}
    out: list[KeypointSequence] = []
    for number, line in enumerate(lines, start=1):
        frames = _parse_line(line, skels, number)
        joints = frames.reshape(-1, NUM_JOINTS, 3) * PT_TO_CANONICAL
        name = sidecars.get("files", [""] * len(lines))[number - 1]
        meta = {"dataset": dataset, "split": split, "line": number,
                "id": name.split("/")[-1] if name else f"{split}-{number}"}
        if name:
            meta["file"] = name
        if name in signers:
            meta["signer"] = signers[name]
        out.append(build_sequence(
            joints, np.ones(joints.shape[:2]), fps=fps, source=skels, fmt="pt_skels",
            normalise=normalise, text=sidecars.get("text", [""] * len(lines))[number - 1],
            gloss=sidecars.get("gloss", [""] * len(lines))[number - 1], meta=meta))
    return out
