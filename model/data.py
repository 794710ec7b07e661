"""The training corpus: every sentence-level pose source in ../shared/data, split train/dev/test.

Sources (see ../shared/data/DATA.md) and how each is split:
    phoenix14t  PT `.skels` (3D)                    its own train / dev / test
    dgs_corpus  `.pose` + `*_metadata.json` (3D)    its train / test; dev = none by default
                                                    (`dgs_dev` sentences of train if asked)
    how2sign    OpenPose JSON folders (2D, z = 0)   by sentence: clips of one sentence never
                                                    straddle splits (`meta["is_2d"] = True`)
Fingerspelling and lexicon items are single signs, not sentences: they are not loaded here.

Every sequence is resampled to 25 fps, normalised (core.cleaning.normalise: neck origin,
shoulder width 1, facing +Z) and Savitzky-Golay smoothed (window 5). Sequences longer than
5 s are cut into 2-5 s phrases only where the text can follow the cut: DGS gloss timings that
match the pose's length, and a sentence with as many punctuation phrases as cuts; otherwise
they stay whole (PHOENIX and How2Sign have no timings).

Full corpora in their published layouts load with `load_phoenix_pt`, `load_how2sign`,
`load_csl_daily` (+ `load_corpus(data_roots={...})`).
"""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..core import cleaning
from ..core.io import load_keypoints
from ..core.sequence import KeypointError, KeypointSequence
from ..core.skeleton import FPS, PARENTS, ZERO_LENGTH_LINKS
from .text import normalize_text, split_phrases

SPLITS: tuple[str, ...] = ("train", "dev", "test")
MIN_PHRASE_S, MAX_PHRASE_S = 2.0, 5.0
# A DGS pose whose frame count is within this fraction of its sentence's annotated duration
# is taken to start at the sentence start, so the gloss timings can place cuts.
ALIGNMENT_TOLERANCE = 0.10

Corpus = dict[str, list[KeypointSequence]]


def default_shared_root() -> Path:
    """../shared/data next to the repository (signgen_bootstrap.SHARED / 'data')."""
    return Path(__file__).resolve().parents[2] / "shared" / "data"


# ---------------------------------------------------------------- preprocessing


def _topological_order() -> list[int]:
    order, frontier = [], [int(np.flatnonzero(PARENTS < 0)[0])]
    while frontier:
        j = frontier.pop(0)
        order.append(j)
        frontier += [int(c) for c in np.flatnonzero(PARENTS == j)]
    return order


_ORDER = _topological_order()


def _smooth_track(values: np.ndarray, valid: np.ndarray, window: int) -> np.ndarray:
    """Savitzky-Golay (order 2) over each valid run of a 1-D signal, runs shorter than the
    window left as they are."""
    from scipy.signal import savgol_filter

    out = values.copy()
    padded = np.concatenate([[False], valid, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    for start, stop in zip(edges[::2], edges[1::2]):
        if stop - start >= window:
            out[start:stop] = savgol_filter(values[start:stop], window, 2)
    return np.maximum(out, 0.0)


def smooth_keep_bones(seq: KeypointSequence, window: int = 5) -> KeypointSequence:
    """Savitzky-Golay smoothing of bone directions and bone lengths separately.

    Plain per-joint smoothing (core.cleaning.smooth) shortens fast-moving fingertip bones:
    on PHOENIX it pushed 90 % of frames past the 5 % bone tolerance. Here the smoothed
    joints only give each bone's direction; each bone's length is its own length track,
    smoothed with the same filter, and the skeleton is rebuilt outwards from the neck."""
    smoothed = cleaning.smooth(seq, window=window).joints.astype(np.float64)
    original = seq.joints.astype(np.float64)
    out = smoothed.copy()
    mask = seq.mask
    for j in _ORDER:
        p = int(PARENTS[j])
        if p < 0:
            continue
        ok = mask[:, j] & mask[:, p]
        if (p, j) in ZERO_LENGTH_LINKS:
            # hand root vs arm wrist: two detectors' guesses of one point, no bone direction
            out[ok, j] = out[ok, p] + (smoothed[ok, j] - smoothed[ok, p])
            continue
        length = _smooth_track(np.linalg.norm(original[:, j] - original[:, p], axis=-1), ok, window)
        direction = smoothed[:, j] - smoothed[:, p]
        norm = np.linalg.norm(direction, axis=-1)
        use = ok & (norm > 1e-9) & (length > 1e-9)
        out[use, j] = out[use, p] + direction[use] / norm[use, None] * length[use, None]
        keep = ok & ~use  # zero-length links (hand root on the wrist) stay on their parent
        out[keep, j] = out[keep, p] + (original[keep, j] - original[keep, p])
    out[~mask] = 0.0
    return seq.copy(joints=out.astype(np.float32))


def preprocess(seq: KeypointSequence, *, fps: float = FPS, smooth_window: int = 5
               ) -> KeypointSequence:
    """Resample to `fps`, normalise (unless the reader already did), Savitzky-Golay smooth
    (bone-length preserving, `smooth_keep_bones`)."""
    out = cleaning.resample(seq, fps)
    if not out.meta.get("normalised"):
        out = cleaning.normalise(out)
    if smooth_window and out.num_frames >= smooth_window:
        out = smooth_keep_bones(out, window=smooth_window)
    out.meta["preprocessed"] = {"fps": float(fps), "smooth_window": int(smooth_window)}
    return out


@dataclasses.dataclass(frozen=True)
class GlossTiming:
    gloss: str
    start_s: float  # relative to the first frame of the pose
    end_s: float


def gloss_timings(seq: KeypointSequence, tolerance: float = ALIGNMENT_TOLERANCE
                  ) -> list[GlossTiming] | None:
    """Gloss times relative to the pose's first frame, or None when they cannot be trusted
    (no timings, or the pose's length disagrees with the sentence's by > ALIGNMENT_TOLERANCE)."""
    sentence = seq.meta.get("sentence_timing")
    glosses = seq.meta.get("gloss_timings")
    if not sentence or not glosses:
        return None
    duration = (sentence[1] - sentence[0]) / 1000.0
    if duration <= 0 or abs(seq.duration_s - duration) > tolerance * duration:
        return None
    return [GlossTiming(g, (s - sentence[0]) / 1000.0, (e - sentence[0]) / 1000.0)
            for g, s, e in glosses]


def cut_phrases(seq: KeypointSequence, *, min_s: float = MIN_PHRASE_S,
                max_s: float = MAX_PHRASE_S, tolerance: float = ALIGNMENT_TOLERANCE
                ) -> list[KeypointSequence]:
    """Cut a sequence longer than `max_s` into phrases of `min_s`..`max_s` seconds at gloss
    boundaries, when the gloss timings are aligned and the sentence has exactly as many
    punctuation phrases as cuts (so each piece gets its own words); else [seq]."""
    if seq.duration_s <= max_s:
        return [seq]
    timings = gloss_timings(seq, tolerance)
    if not timings:
        return [seq]
    # Greedy: close a phrase at the gap after a gloss once it is >= min_s long and the next
    # gloss would take it past max_s; a short last phrase joins the one before it.
    groups: list[list[GlossTiming]] = [[]]
    start = 0.0
    for k, g in enumerate(timings):
        groups[-1].append(g)
        if k + 1 == len(timings):
            break
        nxt = timings[k + 1]
        cut = 0.5 * (g.end_s + nxt.start_s)
        if cut - start >= min_s and nxt.end_s - start > max_s:
            groups.append([])
            start = cut
    if len(groups) > 1 and seq.duration_s - start < min_s:
        groups[-2].extend(groups.pop())
    groups = [g for g in groups if g]
    phrases = split_phrases(seq.text)
    if len(groups) < 2 or len(phrases) != len(groups):
        return [seq]
    pieces = []
    bounds = [0] + [int(round(0.5 * (groups[i][-1].end_s + groups[i + 1][0].start_s) * seq.fps))
                    for i in range(len(groups) - 1)] + [seq.num_frames]
    for i, (group, phrase) in enumerate(zip(groups, phrases)):
        piece = seq.slice_frames(bounds[i], bounds[i + 1])
        piece.text = phrase
        piece.gloss = " ".join(g.gloss for g in group)
        piece.meta = dict(seq.meta, id=f"{seq.meta.get('id', 'seq')}#{i}", phrase_index=i,
                          parent_id=seq.meta.get("id"))
        pieces.append(piece)
    return pieces


# ---------------------------------------------------------------- per-source loaders


def _tag(seqs: Iterable[KeypointSequence], **meta: object) -> list[KeypointSequence]:
    out = []
    for s in seqs:
        s.meta.update({k: v for k, v in meta.items() if k not in s.meta or k == "split"})
        out.append(s)
    return out


def load_phoenix_pt(root: str | Path, splits: Sequence[str] = SPLITS) -> Corpus:
    """PHOENIX14T in the Progressive Transformers layout: ROOT/{train,dev,test}.skels with
    .text/.gloss/.files beside them (the published PT data, or ../shared/data/phoenix14t_pt50)."""
    root = Path(root)
    corpus: Corpus = {s: [] for s in SPLITS}
    found = False
    for split in splits:
        path = root / f"{split}.skels"
        if not path.exists():
            continue
        found = True
        corpus[split] = _tag(load_keypoints(path), dataset="phoenix14t", split=split,
                             language="de", sign_language="gsg", is_2d=False)
    if not found:
        raise KeypointError(f"{root}: no PHOENIX14T PT split files (train.skels, dev.skels, "
                            "test.skels) found")
    return corpus


def _read_dgs_metadata(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        sentence = data["sentence"]
        glosses = sentence.get("glosses") or {}
        return {"id": str(data.get("id", path.stem)),
                "document_id": str(data.get("document_id", "")),
                "german": str(sentence.get("german", "")),
                "english": str(sentence.get("english", "")),
                "sentence_timing": (float(sentence["start"]), float(sentence["end"])),
                "gloss_timings": [(str(g), float(s), float(e)) for g, s, e in
                                  zip(glosses.get("gloss", []), glosses.get("start", []),
                                      glosses.get("end", []))]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise KeypointError(f"{path}: not a DGS Corpus sentence metadata file ({exc})") from exc


def load_dgs_sample(root: str | Path, *, dev_sentences: int = 0) -> Corpus:
    """DGS Corpus sentences: ROOT/{train,test}/*_original.pose with *_metadata.json.
    Text = the German sentence, gloss = its glosses; the English translation goes in meta.
    `dev_sentences` > 0 moves that many train sentences (last by id) into dev."""
    root = Path(root)
    corpus: Corpus = {s: [] for s in SPLITS}
    for split in ("train", "dev", "test"):
        folder = root / split
        if not folder.is_dir():
            continue
        for pose in sorted(folder.glob("*.pose"), key=_natural_key):
            meta_path = pose.with_name(pose.name.replace("_original.pose", "_metadata.json"))
            meta = _read_dgs_metadata(meta_path) if meta_path.exists() else None
            for seq in load_keypoints(pose):
                seq.meta.update(dataset="dgs_corpus", split=split, language="de",
                                sign_language="gsg", is_2d=False)
                seq.meta.setdefault("id", pose.stem)
                if meta:
                    seq.text = meta["german"]
                    seq.gloss = " ".join(g for g, _, _ in meta["gloss_timings"])
                    seq.meta.update(id=meta["id"], document_id=meta["document_id"],
                                    text_en=meta["english"],
                                    sentence_timing=list(meta["sentence_timing"]),
                                    gloss_timings=[list(g) for g in meta["gloss_timings"]])
                corpus[split].append(seq)
    if not any(corpus.values()):
        raise KeypointError(f"{root}: no DGS .pose files under train/ or test/")
    if dev_sentences > 0 and corpus["train"]:
        moved = corpus["train"][-dev_sentences:]
        corpus["train"] = corpus["train"][:-dev_sentences]
        for s in moved:
            s.meta["split"] = "dev"
        corpus["dev"] += moved
    return corpus


def _natural_key(path: Path) -> list:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.name)]


_HOW2SIGN_SPLIT_NAMES = {"train": "train", "val": "dev", "dev": "dev", "test": "test"}


def _how2sign_texts(root: Path) -> dict[str, str]:
    """clip name -> sentence, from the published realigned CSVs (tab-separated, columns
    SENTENCE_NAME and SENTENCE) and/or SPLIT.files + SPLIT.text pairs."""
    texts: dict[str, str] = {}
    for path in sorted(root.rglob("*.csv")):
        with path.open(encoding="utf-8", newline="") as f:
            reader = csv.DictReader(f, delimiter="\t")
            if reader.fieldnames and {"SENTENCE_NAME", "SENTENCE"} <= set(reader.fieldnames):
                for row in reader:
                    texts[row["SENTENCE_NAME"].strip()] = row["SENTENCE"].strip()
    for files in sorted(root.rglob("*.files")):
        text_path = files.with_suffix(".text")
        if not text_path.exists():
            continue
        names = files.read_text(encoding="utf-8").splitlines()
        lines = text_path.read_text(encoding="utf-8").splitlines()
        if len(names) != len(lines):
            raise KeypointError(f"{text_path}: {len(lines)} lines but {files.name} has "
                                f"{len(names)}")
        texts.update({n.strip(): t.strip() for n, t in zip(names, lines)})
    return texts


def _clip_split(folder: Path, root: Path) -> str | None:
    for part in reversed(folder.relative_to(root).parts[:-1]):
        key = part.lower().split("_")[0]
        if key in _HOW2SIGN_SPLIT_NAMES:
            return _HOW2SIGN_SPLIT_NAMES[key]
    return None


def split_by_sentence(seqs: list[KeypointSequence],
                      fractions: tuple[float, float, float] = (0.6, 0.0, 0.4)) -> Corpus:
    """Assign whole sentences (all clips with the same normalised text) to train/dev/test in
    order of first appearance, so no test sentence is ever trained on; at least one sentence
    goes to test when there are two or more."""
    groups: dict[str, list[KeypointSequence]] = {}
    for s in seqs:
        groups.setdefault(normalize_text(s.text, s.meta.get("language", "auto")), []).append(s)
    keys = list(groups)
    n = len(keys)
    n_test = max(1, int(round(fractions[2] * n))) if n >= 2 else 0
    n_dev = int(round(fractions[1] * n)) if n - n_test >= 2 else 0
    n_train = n - n_dev - n_test
    corpus: Corpus = {s: [] for s in SPLITS}
    for i, key in enumerate(keys):
        split = "train" if i < n_train else ("dev" if i < n_train + n_dev else "test")
        for s in groups[key]:
            s.meta["split"] = split
            s.meta["split_by"] = "sentence"
            corpus[split].append(s)
    return corpus


def load_how2sign(root: str | Path, *, resplit_by_sentence: bool | None = None) -> Corpus:
    """How2Sign OpenPose output: any folder tree with one folder of *_keypoints.json per clip
    (published: SPLIT_2D_keypoints/openpose_output/json/CLIP/), texts from
    how2sign_realigned_SPLIT.csv or SPLIT.files/.text. 2D: z = 0, meta['is_2d'] = True.

    A split comes from the path ('train', 'val', 'test'); when only one split is present (the
    shared sample is all 'dev') the clips are re-split by sentence (`split_by_sentence`)."""
    root = Path(root)
    texts = _how2sign_texts(root)
    clip_dirs = sorted(Path(d) for d, _, files in os.walk(root, followlinks=True)
                       if any(f.endswith("_keypoints.json") for f in files))
    if not clip_dirs:
        raise KeypointError(f"{root}: no OpenPose *_keypoints.json folders found")
    by_split: Corpus = {s: [] for s in SPLITS}
    loaded: list[KeypointSequence] = []
    for folder in clip_dirs:
        name = folder.name
        text = texts.get(name, "")
        if not text:
            continue  # a clip without its sentence is no text->pose sample
        for seq in load_keypoints(folder):
            seq.text = text
            seq.meta.update(dataset="how2sign", language="en", sign_language="ase", is_2d=True,
                            id=name)
            split = _clip_split(folder, root) or "train"
            seq.meta["split"] = split
            by_split[split].append(seq)
            loaded.append(seq)
    if not loaded:
        raise KeypointError(f"{root}: OpenPose clips found but none has a sentence in a "
                            "how2sign_realigned_*.csv or SPLIT.files/.text")
    present = [s for s in SPLITS if by_split[s]]
    if resplit_by_sentence is None:
        resplit_by_sentence = len(present) == 1
    return split_by_sentence(loaded) if resplit_by_sentence else by_split


_POSE_SUFFIXES = (".pose", ".npz", ".skels")


def load_csl_daily(root: str | Path) -> Corpus:
    """CSL-Daily keypoints, if a user has extracted them: ROOT/csl_daily.SPLIT.tsv (columns
    name, gloss, text; the layout of ../shared/data/annotations) and, for each name, a keypoint
    file ROOT/**/NAME.pose|.npz or an OpenPose folder ROOT/**/NAME/. Names without keypoints
    are skipped; none at all is an error."""
    root = Path(root)
    files: dict[str, Path] = {}
    for folder, _, names in os.walk(root, followlinks=True):  # symlinked trees too
        if any(n.endswith("_keypoints.json") for n in names):
            files.setdefault(Path(folder).name, Path(folder))
        for n in names:
            if Path(n).suffix in _POSE_SUFFIXES:
                files.setdefault(Path(n).stem, Path(folder) / n)
    corpus: Corpus = {s: [] for s in SPLITS}
    tsvs = sorted(root.glob("csl_daily.*.tsv"))
    if not tsvs:
        raise KeypointError(f"{root}: no csl_daily.SPLIT.tsv annotation files")
    for tsv in tsvs:
        split = tsv.name.split(".")[1]
        if split not in SPLITS:
            continue
        with tsv.open(encoding="utf-8", newline="") as f:
            for row in csv.DictReader(f, delimiter="\t"):
                path = files.get(row["name"])
                if path is None:
                    continue
                for seq in load_keypoints(path):
                    seq.text, seq.gloss = row["text"], row["gloss"]
                    seq.meta.update(dataset="csl_daily", split=split, language="zh",
                                    sign_language="csl", id=row["name"],
                                    is_2d=bool(np.allclose(seq.joints[..., 2], 0.0)))
                    corpus[split].append(seq)
    if not any(corpus.values()):
        raise KeypointError(f"{root}: no CSL-Daily sentence has a keypoint file")
    return corpus


# ---------------------------------------------------------------- the corpus


_SHARED_LAYOUT = {"phoenix14t": "phoenix14t_pt50", "dgs_corpus": "dgs_corpus_sample",
                  "how2sign": "how2sign_openpose"}
_LOADERS = {"phoenix14t": load_phoenix_pt, "dgs_corpus": load_dgs_sample,
            "how2sign": load_how2sign, "csl_daily": load_csl_daily}


def load_corpus(shared_root: str | Path | None = None, *,
                sources: Sequence[str] = ("phoenix14t", "dgs_corpus", "how2sign"),
                data_roots: dict[str, str | Path] | None = None, include_2d: bool = True,
                process: bool = True, segment: bool = True) -> Corpus:
    """{'train', 'dev', 'test'} lists of sentence sequences from every source.

    shared_root: the folder holding the shared samples (default ../shared/data).
    data_roots:  {source: folder} for full corpora in their published layouts; a source named
                 here is read from that folder instead of the shared sample ('csl_daily' is
                 only read from a data root).
    include_2d:  keep How2Sign's 2D clips (flagged meta['is_2d']).
    process:     resample 25 fps + normalise + Savitzky-Golay 5; segment: cut > 5 s sequences
                 into phrases where gloss timings allow.
    """
    shared = Path(shared_root) if shared_root is not None else default_shared_root()
    data_roots = dict(data_roots or {})
    unknown = set(data_roots) - set(_LOADERS)
    if unknown:
        raise ValueError(f"unknown corpus names {sorted(unknown)}; known: {sorted(_LOADERS)}")
    names = list(dict.fromkeys(list(sources) + list(data_roots)))
    corpus: Corpus = {s: [] for s in SPLITS}
    for name in names:
        if name not in _LOADERS:
            raise ValueError(f"unknown corpus {name!r}; known: {sorted(_LOADERS)}")
        if name in data_roots:
            folder = Path(data_roots[name])
        elif name in _SHARED_LAYOUT:
            folder = shared / _SHARED_LAYOUT[name]
        else:
            continue
        if not folder.exists():
            raise KeypointError(f"{folder}: corpus folder for {name} does not exist")
        part = _LOADERS[name](folder)
        for split in SPLITS:
            for seq in part.get(split, []):
                if seq.meta.get("is_2d") and not include_2d:
                    continue
                seq = preprocess(seq) if process else seq
                corpus[split].extend(cut_phrases(seq) if segment else [seq])
    check_no_leak(corpus)
    return corpus


def check_no_leak(corpus: Corpus, *, strict_text: bool = False) -> list[str]:
    """Raise ValueError if a dev/test sequence (id) is also in train, or if a dev/test sentence
    is in train for a data set this module split by sentence (`meta["split_by"] ==
    "sentence"`). Published splits are kept as published: the official PHOENIX14T test repeats
    32 of its 642 sentences from train (different videos), so there a repeated sentence is
    only warned about (and returned), unless `strict_text`."""
    def key(s: KeypointSequence) -> tuple[str, str]:
        return (str(s.meta.get("dataset", "")),
                str(s.meta.get("parent_id") or s.meta.get("id", "")))

    train_ids = {key(s) for s in corpus.get("train", [])}
    train_texts = {normalize_text(s.text, s.meta.get("language", "auto"))
                   for s in corpus.get("train", []) if s.text}
    repeated: list[str] = []
    for split in ("dev", "test"):
        for s in corpus.get(split, []):
            if key(s) in train_ids:
                raise ValueError(f"{split} sequence {key(s)} is also in train")
            if s.text and normalize_text(s.text, s.meta.get("language", "auto")) in train_texts:
                message = f"{split} sentence {s.text!r} ({key(s)}) also occurs in train"
                if strict_text or s.meta.get("split_by") == "sentence":
                    raise ValueError(message)
                repeated.append(message)
    if repeated:
        warnings.warn(f"{len(repeated)} dev/test sentences also occur in train (published "
                      f"split kept; different recordings): {repeated[0]}", stacklevel=2)
    return repeated


def describe(corpus: Corpus) -> dict:
    """Counts, frames and seconds per split and data set (for logs and docs)."""
    out: dict = {}
    for split, seqs in corpus.items():
        per: dict[str, dict[str, float]] = {}
        for s in seqs:
            d = per.setdefault(str(s.meta.get("dataset", "?")), {"sequences": 0, "frames": 0})
            d["sequences"] += 1
            d["frames"] += s.num_frames
        out[split] = per
    return out


def texts(corpus: Corpus, split: str = "train") -> list[str]:
    return [s.text for s in corpus[split]]
