"""Training corpus (model/data.py) and augmentation + KALS QC (model/augment.py) on the real
shared samples."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from signgen.core import kinematics as kin
from signgen.core.sequence import KeypointError
from signgen.model import augment as aug
from signgen.model import data
from signgen.model.text import normalize_text


@pytest.fixture(scope="module")
def corpus(shared_data: Path) -> data.Corpus:
    return data.load_corpus(shared_data)


def test_corpus_has_every_split_and_source(corpus: data.Corpus) -> None:
    stats = data.describe(corpus)
    assert set(corpus) == {"train", "dev", "test"}
    assert stats["train"]["phoenix14t"]["sequences"] == 5
    assert stats["dev"]["phoenix14t"]["sequences"] == 5
    assert stats["test"]["phoenix14t"]["sequences"] == 5
    assert stats["train"]["dgs_corpus"]["sequences"] == 16
    assert stats["test"]["dgs_corpus"]["sequences"] == 16
    # 5 How2Sign clips of 3 sentences: whole sentences per split
    assert stats["train"]["how2sign"]["sequences"] + stats["test"]["how2sign"]["sequences"] == 5
    datasets = {s.meta["dataset"] for split in corpus.values() for s in split}
    assert datasets == {"phoenix14t", "dgs_corpus", "how2sign"}  # no lexicon/fingerspelling


def test_no_test_sequence_or_sentence_in_train(corpus: data.Corpus) -> None:
    train_ids = {(s.meta["dataset"], s.meta["id"]) for s in corpus["train"]}
    train_texts = {normalize_text(s.text, s.meta["language"]) for s in corpus["train"]}
    for split in ("dev", "test"):
        for s in corpus[split]:
            assert (s.meta["dataset"], s.meta["id"]) not in train_ids
            assert normalize_text(s.text, s.meta["language"]) not in train_texts
    leaky = {k: list(v) for k, v in corpus.items()}
    leaky["test"] = leaky["test"] + [leaky["train"][0]]
    with pytest.raises(ValueError, match="also in train"):
        data.check_no_leak(leaky)
    # a published split may repeat a sentence in another recording: warned, not fatal ...
    phoenix = next(s for s in corpus["train"] if s.meta["dataset"] == "phoenix14t")
    retake = phoenix.copy(meta=dict(phoenix.meta, id="another-video"))
    repeated = {k: list(v) for k, v in corpus.items()}
    repeated["test"] = repeated["test"] + [retake]
    with pytest.warns(UserWarning, match="1 dev/test sentences"):
        assert len(data.check_no_leak(repeated)) == 1
    with pytest.raises(ValueError, match="also occurs in train"):
        data.check_no_leak(repeated, strict_text=True)
    # ... but never where this module made the split (How2Sign by sentence)
    how2sign = next(s for s in corpus["train"] if s.meta["dataset"] == "how2sign")
    assert how2sign.meta["split_by"] == "sentence"
    retake = how2sign.copy(meta=dict(how2sign.meta, id="another-clip"))
    repeated["test"] = corpus["test"] + [retake]
    with pytest.raises(ValueError, match="also occurs in train"):
        data.check_no_leak(repeated)


def test_sequences_are_preprocessed_sentences(corpus: data.Corpus) -> None:
    for split, seqs in corpus.items():
        for s in seqs:
            assert s.fps == 25.0 and s.meta["split"] == split
            assert s.text.strip(), s.meta
            assert s.meta["preprocessed"] == {"fps": 25.0, "smooth_window": 5}
            neck = s.joints[s.mask[:, 1], 1]
            assert np.abs(neck).max() < 1e-4  # neck at the origin
            width = np.linalg.norm(s.joints[:, 5] - s.joints[:, 2], axis=-1)
            assert abs(np.median(width[s.mask[:, 2] & s.mask[:, 5]]) - 1.0) < 0.05
    dgs = [s for s in corpus["train"] if s.meta["dataset"] == "dgs_corpus"]
    assert all(s.gloss for s in dgs)  # German text + glosses; English in meta (one is empty)
    assert sum(bool(s.meta["text_en"]) for s in dgs) == 15
    how2sign = [s for seqs in corpus.values() for s in seqs if s.meta["dataset"] == "how2sign"]
    assert all(s.meta["is_2d"] and s.meta["language"] == "en" for s in how2sign)
    phoenix = [s for s in corpus["test"] if s.meta["dataset"] == "phoenix14t"]
    assert not any(s.meta["is_2d"] for s in phoenix)


def test_how2sign_split_by_sentence(shared_data: Path) -> None:
    h2s = data.load_how2sign(shared_data / "how2sign_openpose")
    by_text = {}
    for split, seqs in h2s.items():
        for s in seqs:
            by_text.setdefault(s.text, set()).add(split)
    assert len(by_text) == 3 and all(len(v) == 1 for v in by_text.values())
    assert h2s["test"] and h2s["train"]


def test_exclude_2d(shared_data: Path) -> None:
    c = data.load_corpus(shared_data, include_2d=False, sources=("how2sign",))
    assert sum(len(v) for v in c.values()) == 0


def test_dgs_dev_slice(shared_data: Path) -> None:
    c = data.load_dgs_sample(shared_data / "dgs_corpus_sample", dev_sentences=2)
    assert len(c["train"]) == 14 and len(c["dev"]) == 2 and len(c["test"]) == 16
    assert all(s.meta["split"] == "dev" for s in c["dev"])


def test_cut_phrases_at_real_gloss_timings(shared_data: Path) -> None:
    c = data.load_corpus(shared_data, sources=("dgs_corpus",))
    long = [s for s in c["train"] if s.duration_s > 5.0]
    assert long, "the DGS sample has a sentence over 5 s"
    seq = long[0]
    # Its pose (6.1 s) is 16 % shorter than the annotated sentence (7.3 s): not trusted by
    # default, so it stays whole ...
    assert data.gloss_timings(seq) is None and data.cut_phrases(seq) == [seq]
    # ... and with a looser tolerance it is cut at a gloss gap into its two clauses.
    pieces = data.cut_phrases(seq, min_s=1.0, tolerance=0.2)
    assert len(pieces) == 2
    assert sum(p.num_frames for p in pieces) == seq.num_frames
    assert pieces[0].text.endswith(",") and pieces[1].text.endswith("?")
    assert all(p.duration_s <= 5.0 for p in pieces)
    assert " ".join(p.gloss for p in pieces) == seq.gloss


def test_full_corpus_layouts(shared_data: Path, tmp_path: Path) -> None:
    # How2Sign as published: SPLIT_2D_keypoints/openpose_output/json/CLIP + realigned CSVs
    source = shared_data / "how2sign_openpose"
    names = (source / "dev.files").read_text(encoding="utf-8").splitlines()
    sentences = dict(zip(names, (source / "dev.text").read_text(encoding="utf-8").splitlines()))
    clips = sorted(p for p in (source / "clips" / "dev" / "json").iterdir())
    root = tmp_path / "how2sign"
    for split, chosen in (("train", clips[:3]), ("val", clips[3:4]), ("test", clips[4:])):
        json_dir = root / f"{split}_2D_keypoints" / "openpose_output" / "json"
        json_dir.mkdir(parents=True)
        with (root / f"how2sign_realigned_{split}.csv").open("w", encoding="utf-8") as f:
            f.write("VIDEO_ID\tVIDEO_NAME\tSENTENCE_ID\tSENTENCE_NAME\tSTART_REALIGNED\t"
                    "END_REALIGNED\tSENTENCE\n")
            for clip in chosen:
                (json_dir / clip.name).symlink_to(clip, target_is_directory=True)
                f.write(f"x\tx\tx\t{clip.name}\t0\t1\t{sentences[clip.name]}\n")
    h2s = data.load_how2sign(root)
    assert [len(h2s[s]) for s in data.SPLITS] == [3, 1, 1]
    assert h2s["dev"][0].text == sentences[clips[3].name]
    # CSL-Daily keypoints (if a user has them): annotation TSV + NAME.pose files
    csl_root = tmp_path / "csl"
    (csl_root / "poses").mkdir(parents=True)
    poses = sorted((shared_data / "dgs_corpus_sample" / "train").glob("*.pose"))[:3]
    with (shared_data / "annotations" / "csl_daily.train.tsv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))[:5]
    with (csl_root / "csl_daily.train.tsv").open("w", encoding="utf-8") as f:
        f.write("name\tgloss\ttext\n")
        for row, pose in zip(rows, poses + [None, None]):
            f.write(f"{row['name']}\t{row['gloss']}\t{row['text']}\n")
            if pose is not None:
                (csl_root / "poses" / f"{row['name']}.pose").symlink_to(pose)
    csl = data.load_csl_daily(csl_root)
    assert len(csl["train"]) == 3  # names without keypoints are skipped
    assert csl["train"][0].text == rows[0]["text"] and csl["train"][0].meta["language"] == "zh"
    both = data.load_corpus(shared_data, sources=(), data_roots={"csl_daily": csl_root})
    assert len(both["train"]) == 3
    with pytest.raises(KeypointError, match="no PHOENIX14T"):
        data.load_phoenix_pt(tmp_path)
    with pytest.raises(ValueError, match="unknown corpus"):
        data.load_corpus(shared_data, data_roots={"nope": tmp_path})


# ---------------------------------------------------------------- augmentation


@pytest.fixture(scope="module")
def train_3d(corpus: data.Corpus) -> list:
    return [s for s in corpus["train"] if not s.meta["is_2d"]]


def test_geometric_augmentations_keep_the_skeleton(train_3d: list) -> None:
    seq = train_3d[0]
    rotated = aug.rotate_vertical(seq, 5.0)
    assert np.allclose(kin.bone_lengths(rotated.joints), kin.bone_lengths(seq.joints), atol=1e-5)
    assert np.allclose(rotated.joints[..., 1], seq.joints[..., 1])  # about the vertical
    assert not np.allclose(rotated.joints, seq.joints)
    mirrored = aug.mirror(seq)
    assert mirrored.meta["mirrored"]
    # the right wrist of the mirror is the reflected left wrist
    assert np.allclose(mirrored.joints[:, 4, 0], -seq.joints[:, 7, 0])
    assert np.allclose(aug.mirror(mirrored).joints, seq.joints)
    assert aug.time_shift(seq, 2).num_frames == seq.num_frames + 2
    assert np.allclose(aug.time_shift(seq, 2).joints[2:], seq.joints)
    assert np.allclose(aug.time_shift(seq, -2).joints, seq.joints[2:])
    noisy = aug.hand_noise(seq, 0.005, np.random.default_rng(0))
    assert np.allclose(noisy.joints[:, :8], seq.joints[:, :8])  # body untouched
    assert 0.003 < np.std(noisy.joints[:, 8:] - seq.joints[:, 8:]) < 0.007


def test_quality_check_drops_broken_samples(train_3d: list) -> None:
    limits = aug.training_limits(train_3d)
    seq = train_3d[0]
    passed = aug.quality_check(seq, aug.rotate_vertical(seq, 3.0), limits)
    assert passed.ok and passed.max_bone_change < 1e-4
    stretched = seq.copy()
    stretched.joints[:, 3] = stretched.joints[:, 2] + 1.2 * (seq.joints[:, 3] - seq.joints[:, 2])
    result = aug.quality_check(seq, stretched, limits)
    assert not result.ok and "bone length" in result.reason and result.max_bone_change > 0.05
    bent = aug.hand_noise(seq, 0.05, np.random.default_rng(1))
    result = aug.quality_check(seq, bent, limits)
    assert not result.ok and result.angle_violation_fraction > 0.10
    with pytest.raises(ValueError, match="frame-aligned"):
        aug.quality_check(seq, aug.time_shift(seq, 1), limits)


def test_augment_corpus_reports_qc(train_3d: list) -> None:
    clean, report = aug.augment_corpus(train_3d, copies=2, seed=0,
                                       config=aug.AugmentConfig(hand_noise_std=0.0))
    assert report.dropped == 0 and len(clean) == 2 * len(train_3d)
    assert all(s.meta["augmented"] and s.meta["parent_id"] for s in clean)
    noisy, report = aug.augment_corpus(train_3d, copies=2, seed=0)
    # measured: noise N(0, 0.005) on 3-5 cm finger segments lengthens the shortest ones by
    # > 5 %, so QC drops most (14 of 63 kept for 3 copies) of the noisy samples
    assert report.kept + report.dropped == 2 * len(train_3d)
    assert report.dropped > 0 and all("bone length" in r or "angles" in r for r in report.reasons)
    assert len(noisy) == report.kept


def _bone_bad_fraction(seq) -> float:
    from signgen.core import kals

    result = kals.check(seq.joints, seq.mask)
    return float((np.abs(np.nan_to_num(result.bone_error)) > 0.05).any(axis=1).mean())


def test_smoothing_keeps_bone_lengths(shared_data: Path) -> None:
    from signgen.core import cleaning

    raw = data.load_corpus(shared_data, sources=("phoenix14t", "dgs_corpus"), process=False)
    done = data.load_corpus(shared_data, sources=("phoenix14t", "dgs_corpus"))
    for before, after in zip(raw["test"], done["test"]):
        assert before.meta["id"] == after.meta["id"]
        assert not np.allclose(after.joints, before.joints)  # it did smooth
        # no frame gains a bone-length violation (MediaPipe DGS has them everywhere already)
        assert _bone_bad_fraction(after) <= _bone_bad_fraction(before) + 1e-9
        if before.meta["dataset"] == "phoenix14t":
            assert kin.jerk(after.joints) < 0.7 * kin.jerk(before.joints)
            seen = kin.bone_mask(before.mask)
            change = np.abs(kin.bone_lengths(after.joints)[seen]
                            / kin.bone_lengths(before.joints)[seen] - 1.0)
            assert np.median(change) < 0.01
    # plain per-joint Savitzky-Golay would have bent PHOENIX fingertip bones past 5 %
    phoenix = raw["test"][0]
    plain = cleaning.smooth(phoenix, window=5)
    assert _bone_bad_fraction(plain) > 0.5 > _bone_bad_fraction(phoenix)
