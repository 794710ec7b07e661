"""Lexicon folders from recordings: videos, `.pose` or MediaPipe landmark JSON named by word.

`build_lexicon(source, out, sign_language)` writes the folder format `planner.lexicon` reads
(index.csv + one `.pose` per sign, docs/lexicon.md). Each recording is
  1. read without normalisation (core.io: video through MediaPipe Holistic, .pose, landmark
     JSON) and normalised in the image plane as the lexicon reader does (neck origin, x-y
     shoulder width 1: MediaPipe body depth is in another unit);
  2. trimmed: leading and trailing *rest* frames go, i.e. frames where no hand is detected
     or every detected wrist hangs below REST_WRIST_Y (arms down, hands in the lap);
  3. normalised to the one reference signer (`joins.fit_to_reference`: every bone at
     `REFERENCE_BONE_LENGTHS`, directions kept, MediaPipe arms lifted), and then masked again
     where the recording had no data, so a missing hand stays missing (confidence 0) for the
     planner's own gap policy instead of being invented here.
Single letters (one character, or the source's 'alphabet' category) go into `letters/`, a
separate alphabet folder, because a folder is either an alphabet or a word lexicon.
Per word the report gives the share of frames (after trimming) with both hands tracked.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import unicodedata
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..core.io import load_keypoints, save_keypoints
from ..core.io.video import VIDEO_SUFFIXES
from ..core.sequence import KeypointError, KeypointSequence
from ..core.skeleton import ARM_JOINTS, HAND_START, SIDES
from . import joins
from .lexicon import INDEX_COLUMNS, image_plane_normalise

SOURCE_SUFFIXES = (".pose", ".json") + VIDEO_SUFFIXES
# Wrist height (shoulder widths, + up, neck at 0) below which an arm is at rest: a hanging
# arm's wrist is ~1.5 below the shoulders, a passive hand on the lap 1.2-1.4 (ASL "bad"), while
# ASL "bad" ends its sign with the wrist at -1.02.
REST_WRIST_Y = -1.15
LETTERS_FOLDER = "letters"
_SKIP_NAMES = {"metadata.json", "index.csv"}


class LexiconBuildError(ValueError):
    """The source cannot be turned into a lexicon (nothing usable, a bad CSV row ...)."""


@dataclasses.dataclass
class SignReport:
    word: str
    source: str
    status: str = "ok"               # ok | failed
    error: str = ""
    frames: int = 0                  # recorded frames
    kept: tuple[int, int] = (0, 0)   # [start, stop) after trimming rest frames
    both_hands: float = 0.0          # share of kept frames with both hands tracked
    left_hand: float = 0.0
    right_hand: float = 0.0
    path: str = ""                   # written .pose, relative to the output folder

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["kept"] = list(self.kept)
        return out


def word_of(path: Path) -> str:
    """The word a file is named by: `thank_you.json` -> "thank you"."""
    return unicodedata.normalize("NFC", path.stem.replace("_", " ").strip())


def collect_sources(source: str | os.PathLike) -> list[tuple[str, Path]]:
    """(word, file) pairs: a folder of recordings named by word, or a CSV of word,file
    (paths relative to the CSV; a header row `word,file` is optional)."""
    source = Path(source)
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.is_file()
                       and p.suffix.lower() in SOURCE_SUFFIXES and p.name not in _SKIP_NAMES)
        pairs = [(word_of(p), p) for p in files]
    elif source.is_file() and source.suffix.lower() == ".csv":
        pairs = []
        with source.open(encoding="utf-8-sig", newline="") as handle:
            for number, row in enumerate(csv.reader(handle), start=1):
                if not row or not any(c.strip() for c in row):
                    continue
                if number == 1 and [c.strip().lower() for c in row[:2]] == ["word", "file"]:
                    continue
                if len(row) < 2 or not row[0].strip() or not row[1].strip():
                    raise LexiconBuildError(f"{source} row {number}: expected word,file")
                path = Path(row[1].strip())
                pairs.append((unicodedata.normalize("NFC", row[0].strip()),
                              path if path.is_absolute() else source.parent / path))
    else:
        raise LexiconBuildError(f"{source}: expected a folder of recordings or a word,file CSV")
    if not pairs:
        raise LexiconBuildError(f"{source}: no recordings ({', '.join(SOURCE_SUFFIXES)})")
    return pairs


def rest_trim(seq: KeypointSequence) -> tuple[int, int]:
    """[start, stop) without the leading/trailing rest frames (see REST_WRIST_Y)."""
    active = np.zeros(seq.num_frames, dtype=bool)
    for side in SIDES:
        wrist = ARM_JOINTS[side][2]
        hand = seq.mask[:, HAND_START[side]]
        active |= hand & seq.mask[:, wrist] & (seq.joints[:, wrist, 1] > REST_WRIST_Y)
    if not active.any():
        return 0, seq.num_frames
    frames = np.flatnonzero(active)
    return int(frames[0]), int(frames[-1]) + 1


def normalise_sign(seq: KeypointSequence, source: Path) -> tuple[KeypointSequence, tuple[int, int]]:
    """Image-plane normalisation, rest trimming, the reference signer's proportions; joints the
    recording never had stay masked."""
    seq = image_plane_normalise(seq, source)
    start, stop = rest_trim(seq)
    seq = seq.slice_frames(start, stop)
    fitted, _report = joins.fit_to_reference(seq)
    observed = seq.mask.copy()
    # the neck is placed by construction; hand roots are the arm wrists
    confidence = np.where(observed, 1.0, 0.0).astype(np.float32)
    joints = np.where(observed[..., None], fitted.joints, 0.0).astype(np.float32)
    meta = dict(seq.meta, reference_signer=True, trimmed=[start, stop])
    return seq.copy(joints=joints, confidence=confidence, meta=meta), (start, stop)


def _is_letter(word: str, seq_meta: dict) -> bool:
    return seq_meta.get("category") == "alphabet" or (len(word) == 1 and word.isalpha())


def build_lexicon(source: str | os.PathLike, out: str | os.PathLike, sign_language: str, *,
                  spoken_language: str = "en", keep_holistic: bool = True,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Write the lexicon folder(s) under `out` and return the report (also `out/report.json`).
    A recording that cannot be read is reported and skipped; the others go on."""
    out = Path(out)
    sign_language = sign_language.strip().lower()
    if not sign_language:
        raise LexiconBuildError("a sign language code is needed (e.g. ase)")
    pairs = collect_sources(source)
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[dict[str, str]]] = {"words": [], "letters": []}
    reports: list[SignReport] = []
    used: set[str] = set()
    for word, path in pairs:
        report = SignReport(word=word, source=str(path))
        reports.append(report)
        try:
            options: dict[str, Any] = {}
            if path.suffix.lower() in VIDEO_SUFFIXES and keep_holistic:
                options["pose_out"] = out / "holistic" / f"{path.stem}_holistic.pose"
            raw = load_keypoints(path, normalise=False, fill_gaps=False, **options)[0]
            sign, kept = normalise_sign(raw, path)
        except (KeypointError, OSError) as exc:
            report.status, report.error = "failed", str(exc)
            if log:
                log(f"{word}: FAILED {exc}")
            continue
        kind = "letters" if _is_letter(word, raw.meta) else "words"
        folder = out / LETTERS_FOLDER if kind == "letters" else out
        stem = _unique_stem(path.stem, used)
        relative = f"{stem}.pose"
        save_keypoints(sign, folder / relative)
        hands = sign.mask[:, [HAND_START["left"], HAND_START["right"]]]
        report.frames, report.kept = raw.num_frames, kept
        report.left_hand = round(float(hands[:, 0].mean()), 4)
        report.right_hand = round(float(hands[:, 1].mean()), 4)
        report.both_hands = round(float(hands.all(axis=1).mean()), 4)
        report.path = str((folder / relative).relative_to(out))
        rows[kind].append({"path": relative, "spoken_language": spoken_language,
                           "signed_language": sign_language, "start": "0", "end": "0",
                           "words": word.upper() if kind == "letters" else word,
                           "glosses": word.upper(), "priority": "0"})
        if log:
            log(f"{word}: {kind[:-1]}, frames {kept[0]}-{kept[1]} of {raw.num_frames}, "
                f"both hands tracked in {report.both_hands:.0%}")
    folders = []
    for kind, folder in (("words", out), ("letters", out / LETTERS_FOLDER)):
        if rows[kind]:
            _write_index(folder / "index.csv", rows[kind])
            folders.append(str(folder))
    if not folders:
        raise LexiconBuildError(f"{source}: no recording could be read: "
                                + "; ".join(r.error for r in reports)[:2000])
    summary = {"sign_language": sign_language, "folders": folders,
               "signs": len(rows["words"]), "letters": len(rows["letters"]),
               "failed": sum(r.status == "failed" for r in reports),
               "per_word": [r.as_dict() for r in reports]}
    tmp = out / ".report.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, ensure_ascii=False), encoding="utf-8")
    os.replace(tmp, out / "report.json")
    return summary


def _unique_stem(stem: str, used: set[str]) -> str:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in stem) or "sign"
    name, k = safe, 1
    while name.lower() in used:
        k += 1
        name = f"{safe}_{k}"
    used.add(name.lower())
    return name


def _write_index(path: Path, rows: list[dict[str, str]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(".index.csv.tmp")
    with tmp.open("w", encoding="utf-8", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(INDEX_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
