"""Baselines (PT-style regressor, NN retrieval) and the checks that read the generator's HLC,
on the real shared corpus."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from signgen.core.sequence import KeypointSequence
from signgen.model import data
from signgen.model.baselines.progressive import ProgressiveTransformerBaseline
from signgen.model.baselines.retrieval import RetrievalBaseline, time_scale
from signgen.model.eval import model_checks


@pytest.fixture(scope="module")
def corpus(shared_data: Path) -> data.Corpus:
    return data.load_corpus(shared_data, sources=("phoenix14t", "dgs_corpus"))


def test_retrieval_picks_the_most_similar_training_sentence(corpus: data.Corpus) -> None:
    train = corpus["train"]
    nn_baseline = RetrievalBaseline(train)
    for s in train[:5]:
        out = nn_baseline.generate(s.text.upper(), language="de")  # case does not matter
        assert out.meta["retrieved_id"] == s.meta["id"]
        assert np.allclose(out.joints, s.joints)
    test = corpus["test"][0]
    out = nn_baseline.generate(test.text, language="de")
    assert isinstance(out, KeypointSequence) and out.fps == 25.0 and out.text == test.text
    # 'regen ... schnee ... norden' shares most trigrams with a PHOENIX weather sentence
    assert out.meta["retrieved_id"].endswith("tagesschau-5") or "nord" in out.meta["retrieved_text"]
    fast = nn_baseline.generate(test.text, language="de", speed=2.0)
    assert fast.num_frames == pytest.approx(out.num_frames / 2, abs=1)
    with pytest.raises(ValueError, match="empty"):
        nn_baseline.generate("   ")


def test_time_scale_keeps_ends(corpus: data.Corpus) -> None:
    seq = corpus["train"][0]
    slow = time_scale(seq, 0.5)
    assert slow.num_frames == 2 * (seq.num_frames - 1) + 1
    assert np.allclose(slow.joints[0], seq.joints[0])
    assert np.allclose(slow.joints[-1], seq.joints[-1])
    with pytest.raises(ValueError):
        time_scale(seq, 0.0)


def test_progressive_transformers_baseline_trains_and_decodes(corpus: data.Corpus,
                                                              tmp_path: Path) -> None:
    torch.set_num_threads(1)
    train = corpus["train"][:6]
    untrained = ProgressiveTransformerBaseline.train(train, steps=0)
    model = ProgressiveTransformerBaseline.train(train, steps=60, seed=0)
    target = train[0]
    gen = model.generate(target.text, language="de")
    assert isinstance(gen, KeypointSequence) and gen.joints.shape[1:] == (50, 3)
    counter = np.array(gen.meta["counter"])
    assert 1 <= gen.num_frames <= model.net.cfg.max_frames
    # counter decoding: it stops at the first frame whose counter reaches 1 (or max_frames)
    assert (counter[:-1] < 1.0).all()
    # 60 steps already fit the training poses far better than the untrained net
    assert model.teacher_forced_loss(train) < 0.5 * untrained.teacher_forced_loss(train)
    path = tmp_path / "pt.pt"
    model.save(path)
    again = ProgressiveTransformerBaseline.load(path)
    assert np.allclose(again.generate(target.text, language="de").joints, gen.joints, atol=1e-5)
    assert model.first_frame_latency("regen", "de") > 0.0
    with pytest.raises(ValueError, match="not a SignGen"):
        torch.save({"x": torch.zeros(1)}, tmp_path / "bad.pt")
        ProgressiveTransformerBaseline.load(tmp_path / "bad.pt")


def test_time_generation_reports_fps_and_latency(corpus: data.Corpus) -> None:
    nn_baseline = RetrievalBaseline(corpus["train"])
    texts = [s.text for s in corpus["test"][:3]]
    outputs, timing = model_checks.time_generation(nn_baseline, texts, ["de"] * 3)
    assert len(outputs) == 3 and timing["fps"] > 25 and timing["latency_ms"] > 0


def _tiny_generator(corpus: data.Corpus):
    from signgen.model.config import tiny_model
    from signgen.model.generator import SignGenerator

    torch.manual_seed(0)
    model = SignGenerator(tiny_model(), vocab_size=40)
    flat = np.concatenate([s.joints.reshape(s.num_frames, -1) for s in corpus["train"]])
    model.feat_mean.copy_(torch.from_numpy(flat.mean(0)))
    model.feat_std.copy_(torch.from_numpy(flat.std(0) + 0.05))
    return model.eval()


def test_hsic_and_channel_swap_run_on_the_hlc(corpus: data.Corpus) -> None:
    # An untrained tiny SignGenerator: this checks the plumbing through the real HLC API
    # (encode -> swap -> decode -> denormalise), not the trained model's disentanglement.
    model = _tiny_generator(corpus)
    assert model_checks.torch_model(model) is model
    value = model_checks.latent_hsic(model, corpus["test"][:4])
    assert np.isfinite(value) and value >= 0.0
    a, b = corpus["test"][0], corpus["test"][1]
    swap = model_checks.channel_swap(model, a, b)
    assert swap["frames"] % model.cfg.frame_multiple == 0
    assert swap["frames"] <= min(a.num_frames, b.num_frames)
    for key in ("bones_within_tol_of_A", "bones_within_tol_of_B"):
        assert 0.0 <= swap[key] <= 1.0
    same = model_checks.channel_swap(model, a, a)
    assert same["speed_corr_with_A"] == pytest.approx(same["speed_corr_with_B"])
    assert same["median_bone_error_vs_A"] == pytest.approx(same["median_bone_error_vs_B"])
    summary = model_checks.channel_swap_summary(model, corpus["test"][:3], pairs=3)
    assert set(summary) == set(swap)
