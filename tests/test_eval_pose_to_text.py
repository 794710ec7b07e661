"""The trained pose -> text back-translator on real training sequences of the shared samples."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from signgen.model import data
from signgen.model.eval import metrics as M
from signgen.model.eval.backtranslate import words
from signgen.model.eval.pose_to_text import MIN_FRAMES, PoseToText


@pytest.fixture(scope="module")
def handful(shared_data: Path) -> list:
    corpus = data.load_corpus(shared_data, sources=("phoenix14t", "dgs_corpus"))
    train = [s for s in corpus["train"] if s.text]
    return train[:4] + train[5:8]  # 4 PHOENIX weather + 3 DGS sentences, different lengths


@pytest.fixture(scope="module")
def model(handful: list) -> PoseToText:
    torch.set_num_threads(1)
    return PoseToText.train(handful, steps=150, seed=0)


def _bleu(hyp: list[str], ref: str) -> float:
    return M.bleu([hyp], [words(ref, "de")])["bleu1"]


def test_own_poses_reproduce_own_sentence_better_than_other_poses(model: PoseToText,
                                                                  handful: list) -> None:
    assert model.final_loss < 0.5
    own, other = [], []
    for i, seq in enumerate(handful):
        partner = handful[(i + 1) % len(handful)]
        own.append(_bleu(model.translate_words(seq), seq.text))
        other.append(_bleu(model.translate_words(partner), seq.text))
    assert np.mean(own) > np.mean(other) + 0.3, (own, other)
    assert sum(o > p for o, p in zip(own, other)) >= len(handful) - 1
    scores = model.score(handful, [s.text for s in handful], ["de"] * len(handful))
    assert scores["bleu1"] > 70.0 and scores["rouge_l"] > 70.0


def test_decoding_is_deterministic_and_survives_a_weights_only_round_trip(
        model: PoseToText, handful: list, tmp_path: Path) -> None:
    first = [model.translate(s) for s in handful]
    assert first == [model.translate(s) for s in handful]
    path = tmp_path / "p2t.pt"
    model.save(path)
    torch.load(path, map_location="cpu", weights_only=True)  # plain tensors, lists, numbers
    assert [PoseToText.load(path).translate(s) for s in handful] == first
    # a second training run with the same seed gives the same translator
    again = PoseToText.train(handful[:2], steps=20, seed=3)
    twice = PoseToText.train(handful[:2], steps=20, seed=3)
    assert [again.translate(s) for s in handful] == [twice.translate(s) for s in handful]


def test_short_and_malformed_inputs(model: PoseToText, handful: list, tmp_path: Path) -> None:
    joints = handful[0].joints
    assert model.translate(joints[:0]) == ""  # nothing to read: empty by design
    assert model.translate(joints[: MIN_FRAMES - 1]) == ""
    assert isinstance(model.translate(joints[:MIN_FRAMES]), str)
    with pytest.raises(ValueError, match="50, 3"):
        model.translate(joints[:, :20])
    with pytest.raises(ValueError, match="training sequences"):
        PoseToText.train([s.copy(text="") for s in handful[:2]], steps=1)
    bad = tmp_path / "bad.pt"
    torch.save({"format": "something-else"}, bad)
    with pytest.raises(ValueError, match="bad.pt"):
        PoseToText.load(bad)


def test_cache_is_keyed_by_the_training_data(handful: list, tmp_path: Path) -> None:
    first = PoseToText.cached(handful[:2], tmp_path, steps=10)
    files = list(tmp_path.glob("pose_to_text_*_10.pt"))
    assert len(files) == 1 and first.data_fingerprint in files[0].name
    again = PoseToText.cached(handful[:2], tmp_path, steps=10)
    assert again.translate(handful[0]) == first.translate(handful[0])
    PoseToText.cached(handful[1:3], tmp_path, steps=10)  # other data: a second file
    assert len(list(tmp_path.glob("pose_to_text_*_10.pt"))) == 2
