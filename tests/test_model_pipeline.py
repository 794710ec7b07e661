"""Trainer -> checkpoint -> ONNX -> Generator on real PHOENIX sentences (tiny config)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from signgen.core.skeleton import L_SHOULDER, NECK, R_SHOULDER
from signgen.model.checkpoint import load_checkpoint
from signgen.model.config import preset
from signgen.model.data import load_corpus
from signgen.model.generator import SignGenerator
from signgen.model.inference import Generator, GeneratorError, join_phrases
from signgen.model.onnx_export import export_onnx
from signgen.model.text import Tokenizer
from signgen.model.trainer import Trainer, stage_of

LONG = ("und nun die wettervorhersage für morgen, donnerstag den zwölften august. "
        "mancherorts regnet es auch länger und ergiebig; auch lokale überschwemmungen "
        "sind wieder möglich.")


@pytest.fixture(scope="module")
def trained(tmp_path_factory, shared_data):
    torch.set_num_threads(2)
    torch.manual_seed(int(__import__("os").environ.get("SIGNGEN_TEST_SEED", "0")))
    corpus = load_corpus(shared_data, sources=("phoenix14t",))
    train = corpus["train"]
    mcfg, tcfg = preset("tiny")
    tcfg.epochs, tcfg.batch_size, tcfg.max_frames = 3, 5, 64
    tcfg.stage1_end, tcfg.stage2_end = 1 / 3, 2 / 3  # one epoch per stage
    tok = Tokenizer.build([s.text for s in train])
    out = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    trainer = Trainer(SignGenerator(mcfg, tok.vocab_size), tok, tcfg, train, out,
                      dev=corpus["dev"][:2], progress=False, trained_on={"test": True})
    path = trainer.train()
    onnx = export_onnx(path)
    return trainer, path, onnx


def test_three_stages_log_and_plot(trained) -> None:
    trainer, path, _ = trained
    assert [stage_of(e, trainer.tcfg) for e in range(3)] == [1, 2, 3]
    rows = [json.loads(line) for line in trainer.log_path.read_text().splitlines()]
    assert [r["stage"] for r in rows] == [1, 2, 3]
    assert "codes" not in rows[0] and "codes" in rows[1] and "kals" in rows[2]
    assert all(np.isfinite(r["total"]) for r in rows)
    png = trainer.state_dir / "tiny_losses.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert trainer.resume_path.is_file()


def test_resume_continues_from_saved_state(trained, tmp_path) -> None:
    trainer, _, _ = trained
    with pytest.raises(ValueError, match="no training sequence"):
        Trainer(SignGenerator(trainer.model.cfg, trainer.tokenizer.vocab_size),
                trainer.tokenizer, trainer.tcfg, [], tmp_path / "x.pt", progress=False)
    clone = Trainer(SignGenerator(trainer.model.cfg, trainer.tokenizer.vocab_size),
                    trainer.tokenizer, trainer.tcfg, [s for s in _seqs(trainer)],
                    trainer.out_path, state_dir=trainer.state_dir, progress=False)
    assert clone.load_resume()
    assert clone.epoch == 3 and clone.step == trainer.step
    for k, v in trainer.model.state_dict().items():
        assert torch.equal(v, clone.model.state_dict()[k]), k


def _seqs(trainer):
    from signgen.core.sequence import KeypointSequence
    return [KeypointSequence(s.joints, s.mask.astype(np.float32), text=s.text)
            for s in trainer.samples]


def test_checkpoint_round_trip_weights_only(trained) -> None:
    trainer, path, _ = trained
    raw = torch.load(path, weights_only=True)  # only tensors and primitive containers
    assert raw["format"] == "signgen-generator" and raw["version"] == 1
    assert raw["skeleton"]["joint_names"][1] == "neck"
    payload = load_checkpoint(path)
    assert Tokenizer.from_dict(payload["tokenizer"]).vocab_size == trainer.tokenizer.vocab_size
    for k, v in trainer.ema.shadow.items():
        assert torch.equal(v.cpu(), payload["state_dict"][k]), k


class Payload:  # an arbitrary pickled object: weights_only loading must refuse it
    pass


def test_corrupt_and_foreign_files_raise_generator_error(trained, tmp_path) -> None:
    _, path, _ = trained
    bad = tmp_path / "bad.pt"
    bad.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(GeneratorError, match="bad.pt"):
        Generator.load(bad, backend="torch")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(GeneratorError, match="not a SignGen generator checkpoint"):
        Generator.load(foreign, backend="torch")
    evil = tmp_path / "evil.pt"
    torch.save({"format": "signgen-generator", "payload": Payload()}, evil)
    with pytest.raises(GeneratorError, match="evil.pt"):
        Generator.load(evil, backend="torch")
    bad_onnx = tmp_path / "bad.onnx"
    bad_onnx.write_bytes(b"not an onnx model")
    with pytest.raises(GeneratorError, match="bad.onnx"):
        Generator.load(bad_onnx, backend="onnx")
    with pytest.raises(GeneratorError, match="not found"):
        Generator.load(tmp_path / "none.pt", backend="torch")


def test_onnx_matches_torch_within_1e4(trained) -> None:
    _, path, onnx = trained
    ort, ref = Generator.load(onnx, backend="onnx"), Generator.load(path, backend="torch")
    assert ort.info["backend"] == "onnx" and ref.info["backend"] == "torch"
    for text in ("regen und schnee.", LONG, "größere wolkenlücken im nordwesten"):
        a, b = ort.generate(text, seed=4), ref.generate(text, seed=4)
        assert a.num_frames == b.num_frames
        assert float(np.abs(a.joints - b.joints).max()) <= 1e-4


def test_deterministic_for_text_and_seed(trained) -> None:
    _, _, onnx = trained
    gen = Generator.load(onnx)
    a, b = gen.generate("regen und schnee", seed=1), gen.generate("regen und schnee", seed=1)
    assert np.array_equal(a.joints, b.joints)
    c = gen.generate("regen und schnee", seed=2)
    assert not np.array_equal(a.joints, c.joints)


def test_output_is_canonical_25fps(trained) -> None:
    _, _, onnx = trained
    seq = Generator.load(onnx).generate("heute nacht meist trocken")
    assert seq.fps == 25.0 and seq.joints.shape[1:] == (50, 3)
    assert np.abs(seq.joints[:, NECK]).max() < 1e-5
    width = np.linalg.norm(seq.joints[:, L_SHOULDER] - seq.joints[:, R_SHOULDER], axis=-1)
    assert abs(float(np.median(width)) - 1.0) < 1e-4
    assert seq.text == "heute nacht meist trocken"


def test_empty_text_is_refused(trained) -> None:
    gen = Generator.load(trained[2])
    for text in ("", "   \n\t", " ... !! "):
        with pytest.raises(GeneratorError):
            gen.generate(text)
    with pytest.raises(GeneratorError, match="speed"):
        gen.generate("regen", speed=0.0)


def test_unicode_and_unknown_characters_are_reported(trained) -> None:
    gen = Generator.load(trained[2])
    seq = gen.generate("Regen ☂ 雨 Ωmega 😀")
    assert {"☂", "雨", "ω", "😀"} <= set(seq.meta["oov"])
    assert "r" not in seq.meta["oov"] and seq.num_frames >= 8


def test_speed_scales_the_length(trained) -> None:
    gen = Generator.load(trained[2])
    slow = gen.generate("regen und schnee", speed=0.5, rest=False).num_frames
    fast = gen.generate("regen und schnee", speed=2.0, rest=False).num_frames
    assert slow > 2.5 * fast  # the signing; the rest ends follow the take's own speed


def test_long_text_is_split_and_joined_continuously(trained) -> None:
    gen = Generator.load(trained[2])
    seq = gen.generate(LONG, seed=5, cleanup=False, rest=False)  # the phrases alone
    phrases = seq.meta["phrases"]
    assert len(phrases) == 4 and phrases[0].endswith(",")  # cut at , . ; .
    # the output is exactly the cross-faded phrases, each generated on its own
    parts = [gen.to_canonical(gen._phrase(p, "de", 5, i, 1.0)[0]) for i, p in enumerate(phrases)]
    joined, bounds = join_phrases(parts)
    np.testing.assert_allclose(seq.joints, joined, atol=1e-6)
    assert [tuple(b) for b in seq.meta["phrase_bounds"]] == bounds
    step = np.linalg.norm(np.diff(seq.joints, axis=0), axis=-1).max(axis=-1)  # (T-1,)
    inner = max(float(np.linalg.norm(np.diff(p, axis=0), axis=-1).max()) for p in parts)
    for (start, _), left, right in zip(bounds[1:], parts[:-1], parts[1:]):
        raw_jump = float(np.linalg.norm(right[0] - left[-1], axis=-1).max())
        window = step[max(start - 1, 0): start + 8]
        # no jump: a step at the join is the phrases' own motion plus a fraction of the gap
        # (smoothstep over 6 frames: at most 1.5/7 of it per frame), never the whole gap
        assert window.max() <= inner + 0.25 * raw_jump + 1e-6
    # the join itself: blending two constant poses moves at most ~1/4 of the gap per frame
    a, b = np.zeros((10, 50, 3), np.float32), np.ones((10, 50, 3), np.float32)
    joined, bounds = join_phrases([a, b], fade=6)
    assert joined.shape[0] == 15 and bounds == [(0, 10), (5, 15)]  # fade capped at half
    assert np.abs(np.diff(joined[:, 0, 0])).max() < 0.25
