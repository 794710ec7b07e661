"""Sign lexicons and fingerspelling alphabets: `index.csv` + `.pose` folders, loaded and cached.

A lexicon folder holds `index.csv` with the columns
`path, spoken_language, signed_language, start, end, words, glosses, priority`
(start/end in milliseconds, 0/0 = the whole file) and the `.pose` files it names, relative to the
folder. A folder is either an *alphabet* (every entry is one letter or a short multi-letter unit
such as "SCH") or a *word* lexicon; `kind="auto"` decides from the entries (see `_guess_kind`).

User folders are untrusted: columns are validated, paths must stay inside the folder and every
problem is reported with the file and row. Clips are mapped onto the 50-joint primal skeleton,
trimmed to start/end, resampled to 25 fps and cached in memory and, optionally, on disk as
`.npz` (no pickle) keyed by the pose file's resolved path, size and mtime.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import os
import unicodedata
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..core.sequence import KeypointError, KeypointSequence
from ..core.cleaning import resample
from ..core.io.posefile import read_pose
from ..core.skeleton import FPS, L_SHOULDER, NECK, NUM_JOINTS, R_SHOULDER

INDEX_COLUMNS: tuple[str, ...] = ("path", "spoken_language", "signed_language", "start", "end",
                                  "words", "glosses", "priority")
# Entries of an alphabet are single letters or short units ("SCH", "ال", "Dž"); longer -> words.
_MAX_LETTER_LENGTH = 3
# Part of every cached clip's key: bump it when the reader's output changes (v2: finger depth
# chosen on load, core.finger_depth), so no clip read by an older reader is served.
_CACHE_VERSION = "lexicon-v2"
_MAX_INDEX_BYTES = 20 * 1024 * 1024


class LexiconError(ValueError):
    """A lexicon folder, index row, language or letter is unusable; the message says which."""


@dataclasses.dataclass(frozen=True)
class LexiconEntry:
    """One row of an `index.csv`."""
    folder: Path
    path: Path            # resolved pose file, inside `folder`
    spoken_language: str
    signed_language: str
    start_ms: int
    end_ms: int
    words: str
    glosses: str
    priority: int
    row: int              # 1-based data row number in index.csv (header = row 0)
    line: int = 0         # the row's line in the file, as an editor shows it (0: unknown)

    @property
    def where(self) -> str:
        if self.line:
            return f"{self.folder / 'index.csv'} line {self.line}"
        return f"{self.folder / 'index.csv'} row {self.row}"


@dataclasses.dataclass
class LexiconFolder:
    root: Path
    kind: str             # "letters" | "words"
    entries: list[LexiconEntry]


def match_key(text: str, signed_language: str = "") -> str:
    """The form letters and words are compared in: NFC, lower case, per-language exceptions.

    `str.lower` (not `casefold`) keeps "ß" a single letter; Turkish dotted/dotless i stay
    distinct in tsm; Greek final sigma is the sigma letter.
    """
    text = unicodedata.normalize("NFC", text)
    if signed_language == "tsm":
        text = text.replace("I", "ı").replace("İ", "i")
    text = text.lower().replace("ς", "σ")
    return unicodedata.normalize("NFC", text)


def _guess_kind(entries: Sequence[LexiconEntry]) -> str:
    if entries and all(len(match_key(e.words)) <= _MAX_LETTER_LENGTH and " " not in e.words
                       for e in entries):
        return "letters"
    return "words"


def _parse_int(value: str, column: str, where: str) -> int:
    try:
        number = int(value.strip() or "0")
    except ValueError:
        raise LexiconError(f"{where}: column '{column}' must be an integer, got {value!r}") from None
    return number


def read_index(folder: str | os.PathLike, kind: str = "auto") -> LexiconFolder:
    """Read and validate `folder/index.csv`. Raises LexiconError naming the file and row."""
    root = Path(folder).expanduser()
    if not root.is_dir():
        raise LexiconError(f"lexicon folder not found: {root}")
    root = root.resolve()
    index = root / "index.csv"
    if not index.is_file():
        raise LexiconError(f"{root}: no index.csv in the lexicon folder")
    if index.stat().st_size > _MAX_INDEX_BYTES:
        raise LexiconError(f"{index}: index.csv is larger than {_MAX_INDEX_BYTES} bytes")
    if kind not in ("auto", "letters", "words"):
        raise LexiconError(f"{root}: kind must be auto, letters or words, got {kind!r}")
    with open(index, encoding="utf-8-sig", newline="") as handle:
        try:
            reader = csv.DictReader(handle)
            header = reader.fieldnames or []
            missing = [c for c in INDEX_COLUMNS if c not in header]
            if missing:
                raise LexiconError(f"{index}: missing column(s) {', '.join(missing)}; expected "
                                   f"{','.join(INDEX_COLUMNS)}, found {','.join(header) or 'none'}")
            rows, lines = [], []
            for row in reader:  # the row's first line in the file (blank lines count too)
                rows.append(row)
                inner = sum(v.count("\n") for v in row.values() if isinstance(v, str))
                lines.append(reader.line_num - inner)
        except (csv.Error, UnicodeDecodeError) as exc:
            raise LexiconError(f"{index}: not a readable UTF-8 CSV file ({exc})") from None
    entries: list[LexiconEntry] = []
    for number, (row, line) in enumerate(zip(rows, lines), start=1):
        where = f"{index} line {line}"
        if None in row or any(row.get(c) is None for c in INDEX_COLUMNS):
            raise LexiconError(f"{where}: wrong number of fields")
        relative = row["path"].strip()
        if not relative:
            raise LexiconError(f"{where}: empty 'path'")
        if Path(relative).is_absolute() or relative.startswith(("/", "\\")):
            raise LexiconError(f"{where}: path {relative!r} must be relative to the folder")
        path = (root / relative).resolve()
        if not path.is_relative_to(root):
            raise LexiconError(f"{where}: path {relative!r} points outside the lexicon folder")
        if path.suffix.lower() != ".pose":
            raise LexiconError(f"{where}: path {relative!r} is not a .pose file")
        if not path.is_file():
            raise LexiconError(f"{where}: pose file {relative!r} does not exist")
        start = _parse_int(row["start"], "start", where)
        end = _parse_int(row["end"], "end", where)
        if start < 0 or end < 0 or (end and end <= start):
            raise LexiconError(f"{where}: start/end must be ms with 0 <= start < end "
                               f"(or 0/0 for the whole file), got {start}/{end}")
        words = unicodedata.normalize("NFC", row["words"].strip())
        signed = row["signed_language"].strip().lower()
        if not words:
            raise LexiconError(f"{where}: empty 'words'")
        if not signed:
            raise LexiconError(f"{where}: empty 'signed_language'")
        entries.append(LexiconEntry(
            folder=root, path=path, spoken_language=row["spoken_language"].strip().lower(),
            signed_language=signed, start_ms=start, end_ms=end, words=words,
            glosses=row["glosses"].strip(), priority=_parse_int(row["priority"], "priority", where),
            row=number, line=line))
    if not entries:
        raise LexiconError(f"{index}: the index has no entries")
    return LexiconFolder(root=root, kind=_guess_kind(entries) if kind == "auto" else kind,
                         entries=entries)


def default_lexicon_dirs() -> list[Path]:
    """Folders used when the caller names none.

    `SIGNGEN_LEXICON_DIRS` (os.pathsep separated) wins; otherwise the shared data folders next to
    the repository (`../shared/data/fingerspelling`, `../shared/data/lexicon_sgg`) where present.
    """
    env = os.environ.get("SIGNGEN_LEXICON_DIRS", "").strip()
    if env:
        return [Path(p) for p in env.split(os.pathsep) if p.strip()]
    shared = Path(__file__).resolve().parents[2] / "shared" / "data"
    return [d for d in (shared / "fingerspelling", shared / "lexicon_sgg") if d.is_dir()]


def _file_key(entry: LexiconEntry) -> str:
    stat = entry.path.stat()
    raw = f"{_CACHE_VERSION}|{entry.path}|{stat.st_size}|{stat.st_mtime_ns}|{entry.start_ms}|{entry.end_ms}"
    return hashlib.sha256(raw.encode("utf-8")).hexdigest()[:32]


class Lexicon:
    """All entries of one or more lexicon folders, grouped by sign language.

    letters: `{language: {match_key: [entries, best first]}}` from alphabet folders
    words:   `{language: {match_key: [entries, best first]}}` from word folders
    Best first = higher `priority`, then the earlier folder in `folders`, then the earlier row.
    """

    def __init__(self, folders: Iterable[str | os.PathLike | LexiconFolder] | None = None,
                 cache_dir: str | os.PathLike | None = None) -> None:
        chosen = list(default_lexicon_dirs() if folders is None else folders)
        # No folders at all is allowed (an installed add-on without data): nothing to look up.
        self.folders = [f if isinstance(f, LexiconFolder) else read_index(f) for f in chosen]
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.letters: dict[str, dict[str, list[LexiconEntry]]] = {}
        self.words: dict[str, dict[str, list[LexiconEntry]]] = {}
        order = {folder.root: k for k, folder in enumerate(self.folders)}
        for folder in self.folders:
            table = self.letters if folder.kind == "letters" else self.words
            for entry in folder.entries:
                lang = entry.signed_language
                table.setdefault(lang, {}).setdefault(match_key(entry.words, lang), []).append(entry)
        for table in (self.letters, self.words):
            for by_key in table.values():
                for group in by_key.values():
                    group.sort(key=lambda e: (-e.priority, order[e.folder], e.row))
        self._memory: dict[str, KeypointSequence] = {}

    # ----- what is available -------------------------------------------------------------
    def languages(self) -> list[str]:
        return sorted(set(self.letters) | set(self.words))

    def check_language(self, signed_language: str) -> str:
        lang = signed_language.strip().lower()
        if lang not in self.letters and lang not in self.words:
            raise LexiconError(f"unknown sign language {signed_language!r}; available: "
                               f"{', '.join(self.languages())}")
        return lang

    def alphabet(self, signed_language: str) -> list[str]:
        """The letters (as the index spells them) of a language's fingerspelling alphabet."""
        lang = self.check_language(signed_language)
        return [group[0].words for group in self.letters.get(lang, {}).values()]

    def word_list(self, signed_language: str) -> list[str]:
        lang = self.check_language(signed_language)
        return [group[0].words for group in self.words.get(lang, {}).values()]

    def find_word(self, signed_language: str, words: Sequence[str]) -> tuple[LexiconEntry, int] | None:
        """Longest lexicon entry matching the start of `words`: (entry, words used) or None."""
        table = self.words.get(signed_language, {})
        for count in range(len(words), 0, -1):
            key = match_key(" ".join(words[:count]), signed_language)
            if key in table:
                return table[key][0], count
        return None

    def spell(self, signed_language: str, word: str) -> list[LexiconEntry]:
        """Letter entries spelling `word`, greedy longest match ("SCH" before "S").

        A letter with a diacritic the alphabet lacks is spelled with its base letter
        ("é" -> "E" in gsg). Raises LexiconError listing the alphabet when a character has
        no letter at all.
        """
        lang = self.check_language(signed_language)
        table = self.letters.get(lang, {})
        if not table:
            raise LexiconError(f"sign language {lang!r} has no fingerspelling alphabet in the "
                               f"lexicon folders; languages with one: {', '.join(sorted(self.letters))}")
        longest = max(len(k) for k in table)
        key = match_key(word, lang)
        out: list[LexiconEntry] = []
        i = 0
        while i < len(key):
            if key[i].isspace() or unicodedata.category(key[i]).startswith(("P", "M")) and not any(
                    key.startswith(k, i) for k in table):
                i += 1  # punctuation / stray combining marks between letters are not signed
                continue
            for size in range(min(longest, len(key) - i), 0, -1):
                if key[i:i + size] in table:
                    out.append(table[key[i:i + size]][0])
                    i += size
                    break
            else:
                base = "".join(ch for ch in unicodedata.normalize("NFD", key[i])
                               if not unicodedata.combining(ch))
                if base and base != key[i] and base in table:  # é -> e where there is no é
                    out.append(table[base][0])
                    i += 1
                    continue
                raise LexiconError(
                    f"cannot fingerspell {word!r} in {lang}: no letter for {key[i]!r}; "
                    f"the {lang} alphabet is: {' '.join(self.alphabet(lang))}")
        return out

    # ----- clips -------------------------------------------------------------------------
    def clip(self, entry: LexiconEntry) -> KeypointSequence:
        """The entry's pose file on the primal skeleton, trimmed to start/end, at 25 fps.

        meta: source, lexicon_row, words, signed_language, lexicon_kind.
        """
        key = _file_key(entry)
        if key in self._memory:
            return self._memory[key].copy()
        seq = self._load_disk(key, entry)
        if seq is None:
            seq = self._read(entry)
            self._save_disk(key, seq)
        self._memory[key] = seq
        return seq.copy()

    def _read(self, entry: LexiconEntry) -> KeypointSequence:
        try:
            seq = read_pose_primal(entry.path)
        except KeypointError as exc:
            raise LexiconError(f"{entry.where}: {exc}") from None
        start = int(round(entry.start_ms / 1000.0 * seq.fps))
        stop = seq.num_frames if entry.end_ms == 0 else int(round(entry.end_ms / 1000.0 * seq.fps))
        stop = min(stop, seq.num_frames)  # some indexes give the original video's end time
        if start >= stop:
            raise LexiconError(f"{entry.where}: start {entry.start_ms} ms is past the end of "
                               f"{entry.path.name} ({seq.duration_s * 1000:.0f} ms)")
        seq = seq.slice_frames(start, stop)
        seq = resample(seq, FPS)
        seq.meta.update(source=str(entry.path), lexicon_row=entry.where, words=entry.words,
                        signed_language=entry.signed_language)
        return seq

    def _disk_path(self, key: str) -> Path | None:
        return None if self.cache_dir is None else self.cache_dir / f"{key}.npz"

    def _load_disk(self, key: str, entry: LexiconEntry) -> KeypointSequence | None:
        path = self._disk_path(key)
        if path is None or not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                joints, conf, fps = data["joints"], data["confidence"], float(data["fps"])
            if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
                return None
            return KeypointSequence(joints=joints, confidence=conf, fps=fps,
                                    meta=dict(source=str(entry.path), lexicon_row=entry.where,
                                              words=entry.words,
                                              signed_language=entry.signed_language))
        except (OSError, ValueError, KeyError):
            return None  # a damaged cache file is ignored and rewritten

    def _save_disk(self, key: str, seq: KeypointSequence) -> None:
        path = self._disk_path(key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, joints=seq.joints, confidence=seq.confidence,
                            fps=np.float64(seq.fps))
        os.replace(tmp, path)


# ----- pose files onto the primal skeleton ------------------------------------------------
def read_pose_primal(path: Path) -> KeypointSequence:
    """A `.pose` lexicon file (core.io.posefile) normalised in the image plane only: neck
    (mid-shoulders) at the origin in every frame, median x-y shoulder width 1, no yaw rotation.

    The body depth of MediaPipe files is in another unit (DATA.md), so joins.fit_to_reference
    uses it only as a sign; rotating by it (as core.cleaning.normalise does) would mix it into x.
    """
    return image_plane_normalise(read_pose(path, normalise=False)[0], path)


def image_plane_normalise(seq: KeypointSequence, path: Path | str) -> KeypointSequence:
    """`read_pose_primal`'s normalisation of an unnormalised MediaPipe-derived sequence."""
    joints = seq.joints.astype(np.float64)
    mask = seq.mask
    shoulders = mask[:, L_SHOULDER] & mask[:, R_SHOULDER]
    if not shoulders.any():
        raise KeypointError(f"{path}: the shoulders are never both detected, cannot place the signer")
    frames = np.arange(seq.num_frames)
    seen = np.flatnonzero(shoulders)
    neck = 0.5 * (joints[:, L_SHOULDER] + joints[:, R_SHOULDER])
    neck = np.stack([np.interp(frames, seen, neck[seen, k]) for k in range(3)], axis=-1)
    across = joints[shoulders, L_SHOULDER, :2] - joints[shoulders, R_SHOULDER, :2]
    scale = float(np.median(np.linalg.norm(across, axis=-1)))
    if not np.isfinite(scale) or scale <= 1e-9:
        raise KeypointError(f"{path}: the shoulders coincide, cannot normalise the scale")
    joints = (joints - neck[:, None, :]) / scale
    joints[~mask] = 0.0
    joints[:, NECK] = 0.0  # by construction, also where a shoulder was missed
    confidence = seq.confidence.copy()
    confidence[:, NECK] = np.maximum(confidence[:, NECK], 1.0)  # interpolated where unseen
    meta = dict(seq.meta, normalise_scale=scale, depth="image-plane")
    return seq.copy(joints=joints.astype(np.float32), confidence=confidence, meta=meta)
