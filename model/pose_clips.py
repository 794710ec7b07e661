"""Pose-only clips for the HLC tokenizer (stage 1): fingerspelled letters and lexicon signs.

They have no sentence, so they cannot train text -> codes, but they are the best hand-shape
data in ../shared/data (626 letters in 20 sign languages, 16,183 frames, against 2,168 frames
of training sentences). Each `index.csv` row (path, start/end ms; end 0 = to the file's end)
is read with the corpus readers (`core.io.load_keypoints`) and preprocessed like the
sentences (25 fps, canonical frame, bone-preserving Savitzky-Golay).

Held out for evaluation: every `holdout_every`-th row of each index (rows in file order,
starting with the first), so every kind of clip has unseen examples. Training clips get their
mirror images (left/right swapped) too; held-out clips are kept as recorded.
"""
from __future__ import annotations

import csv
import dataclasses
from pathlib import Path
from typing import Sequence



from ..core.sequence import KeypointError, KeypointSequence
from ..core.skeleton import LEFT_HAND_START, NUM_JOINTS, mirror_confidence, mirror_sagittal
from ..core.io import load_keypoints
from .data import default_shared_root, preprocess

POSE_SOURCES: tuple[str, ...] = ("fingerspelling", "lexicon_sgg")
MIN_FRAMES = 8
MIN_HAND_SHARE = 0.2  # a clip whose hands are seen in fewer frames teaches the tokenizer nothing


@dataclasses.dataclass
class PoseClips:
    train: list[KeypointSequence]     # originals + mirror images
    heldout: list[KeypointSequence]   # originals only
    skipped: list[str]                # "path: reason"

    def describe(self) -> dict:
        def count(seqs: list[KeypointSequence]) -> dict:
            out: dict[str, dict[str, int]] = {}
            for s in seqs:
                d = out.setdefault(str(s.meta.get("dataset")), {"clips": 0, "frames": 0})
                d["clips"] += 1
                d["frames"] += s.num_frames
            return out
        return {"train": count(self.train), "heldout": count(self.heldout),
                "skipped": len(self.skipped)}


def mirrored(seq: KeypointSequence) -> KeypointSequence:
    return seq.copy(joints=mirror_sagittal(seq.joints), confidence=mirror_confidence(seq.confidence),
                    meta=dict(seq.meta, mirrored=True, id=f"{seq.meta.get('id')}#mirror"))


def _read_row(folder: Path, row: dict[str, str]) -> KeypointSequence:
    path = folder / row["path"]
    seq = load_keypoints(path)[0]
    start_ms, end_ms = int(row.get("start") or 0), int(row.get("end") or 0)
    start = int(round(start_ms / 1000.0 * seq.fps))
    stop = seq.num_frames if end_ms == 0 else min(int(round(end_ms / 1000.0 * seq.fps)),
                                                  seq.num_frames)
    if stop - start < 2:
        raise KeypointError(f"{path}: rows {start_ms}-{end_ms} ms leave no frames")
    seq = preprocess(seq.slice_frames(start, stop))
    seq.text, seq.gloss = "", ""  # a letter or a word, not a sentence: stage 1 only
    seq.meta.update(dataset=folder.name, id=row["path"], words=row.get("words", ""),
                    signed_language=row.get("signed_language", ""))
    return seq


def load_pose_clips(shared_root: str | Path | None = None, *,
                    sources: Sequence[str] = POSE_SOURCES, holdout_every: int = 10,
                    mirror: bool = True, max_per_source: int | None = None) -> PoseClips:
    shared = Path(shared_root) if shared_root is not None else default_shared_root()
    out = PoseClips([], [], [])
    for name in sources:
        folder = shared / name
        index = folder / "index.csv"
        if not index.is_file():
            raise KeypointError(f"{index}: pose clip index not found")
        with index.open(encoding="utf-8", newline="") as fh:
            rows = list(csv.DictReader(fh))[:max_per_source]
        for k, row in enumerate(rows):
            try:
                seq = _read_row(folder, row)
            except (KeypointError, OSError, ValueError) as exc:
                out.skipped.append(f"{folder / row.get('path', '?')}: {exc}")
                continue
            hands = seq.mask[:, LEFT_HAND_START:NUM_JOINTS].any(axis=1).mean()
            if seq.num_frames < MIN_FRAMES or hands < MIN_HAND_SHARE:
                out.skipped.append(f"{folder / row['path']}: {seq.num_frames} frames, hands "
                                   f"seen in {100 * hands:.0f} %")
                continue
            if holdout_every and k % holdout_every == 0:
                out.heldout.append(seq)
            else:
                out.train.append(seq)
                if mirror:
                    out.train.append(mirrored(seq))
    return out


def hand_frames_share(seq: KeypointSequence) -> float:
    return float(seq.mask[:, LEFT_HAND_START:NUM_JOINTS].any(axis=1).mean())


__all__ = ["PoseClips", "load_pose_clips", "mirrored", "POSE_SOURCES", "hand_frames_share"]
