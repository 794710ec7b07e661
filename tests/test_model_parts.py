"""RTP phase, HSIC, the ablation switches and the text encoder interface."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from signgen.core.io.skels import read_skels
from signgen.core import kinematics as kin
from signgen.model.config import ModelConfig, preset, tiny_model
from signgen.model.generator import SignGenerator
from signgen.model.losses import hsic
from signgen.model.rtp import RTP, rhythm_alignment_score, rhythm_loss, rhythm_target
from signgen.model.text_encoder import HFTextEncoder


def test_phase_is_monotone_and_bounded() -> None:
    torch.manual_seed(0)
    cfg = tiny_model()
    rtp = RTP(cfg).eval()
    z = torch.randn(3, 40, cfg.d_model) * 5
    text = torch.randn(3, 9, cfg.text_d_model)
    out = rtp(z, text, None, speed=2.0)
    assert (out.dphi > 0).all() and (out.dphi < cfg.alpha_max * 2.0).all()
    assert (torch.diff(out.phi, dim=1) >= 0).all()
    assert out.embedding.shape == (3, 40, cfg.phase_dim)


def test_rhythm_target_uses_core_speed_definition(shared_data) -> None:
    seq = read_skels(shared_data / "phoenix14t_pt50" / "train.skels")[0]
    j = torch.from_numpy(seq.joints.astype(np.float64))[None]
    v = kin.speed(seq.joints)
    target = rhythm_target(j, float(v.mean()))
    np.testing.assert_allclose(target[0].numpy(), v / v.mean(), rtol=1e-6)
    # a phase that follows the speed exactly has zero loss and RAS 1
    dphi = torch.cat([target, target[:, -1:]], dim=1)
    assert float(rhythm_loss(dphi, target)) < 1e-12
    assert rhythm_alignment_score(dphi[0], target[0]) > 0.999


def test_hsic_separates_dependent_from_independent() -> None:
    g = torch.Generator().manual_seed(0)
    a = torch.randn(200, 4, generator=g)
    independent = torch.randn(200, 4, generator=g)
    dependent = a ** 2 + 0.05 * torch.randn(200, 4, generator=g)  # uncorrelated but dependent
    assert float(hsic(a, dependent)) > 5 * float(hsic(a, independent))


@pytest.mark.parametrize("flag", ["use_hierarchy", "use_rtp", "use_mi", "use_kals"])
def test_ablation_switches_build_and_run(flag: str) -> None:
    cfg = dataclasses.replace(tiny_model(), **{flag: False})
    model = SignGenerator(cfg, 30).eval()
    noise = torch.rand(1, 4, 4, model.k_max)
    feats, log_len, dphi = model.generate(torch.tensor([[2, 7, 9, 3]]), noise)
    assert feats.shape == (1, 4 * cfg.down, 150)
    if flag == "use_hierarchy":
        assert not hasattr(model.hlc.shape, "vq_top") and len(model.hlc.codebooks()) == 2
    if flag == "use_rtp":
        assert model.rtp is None and float(dphi.abs().sum()) == 0.0


def test_channel_swap_decodes_mixed_codes() -> None:
    torch.manual_seed(0)
    model = SignGenerator(tiny_model(), 30).eval()
    a, b = torch.randn(1, 32, 150), torch.randn(1, 32, 150)
    sa, _ = model.hlc.encode(a)
    _, mb = model.hlc.encode(b)
    out = model.hlc.decode(sa.latent, mb.latent)
    assert out.shape == (1, 32, 150) and torch.isfinite(out).all()


def test_presets_have_the_thesis_sizes() -> None:
    thesis, _ = preset("thesis")
    assert (thesis.d_model, thesis.enc_layers, thesis.dec_layers, thesis.heads, thesis.ffn,
            thesis.k_top, thesis.k_btm, thesis.code_dim) == (512, 6, 6, 8, 2048, 512, 1024, 128)
    bundled, _ = preset("bundled")
    n = sum(p.numel() for p in SignGenerator(bundled, 60).parameters())
    assert n * 4 < 30 * 2 ** 20  # ships under 30 MB as float32
    assert ModelConfig.from_dict(bundled.to_dict()) == bundled
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")


def test_hf_text_encoder_needs_a_local_folder(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="not a Hugging Face model folder"):
        HFTextEncoder(tiny_model(), str(tmp_path / "missing"))


@pytest.mark.parametrize("flag", ["use_hierarchy", "use_rtp"])
def test_ablated_models_train_export_and_generate(flag: str, tmp_path, shared_data) -> None:
    from signgen.model.data import load_corpus
    from signgen.model.inference import Generator
    from signgen.model.onnx_export import export_onnx
    from signgen.model.text import Tokenizer
    from signgen.model.trainer import Trainer
    torch.manual_seed(0)
    train = load_corpus(shared_data, sources=("phoenix14t",))["train"][:3]
    mcfg, tcfg = preset("tiny")
    mcfg = dataclasses.replace(mcfg, **{flag: False})
    tcfg.epochs, tcfg.max_frames = 3, 48
    tcfg.stage1_end, tcfg.stage2_end = 1 / 3, 2 / 3
    tok = Tokenizer.build([s.text for s in train])
    path = Trainer(SignGenerator(mcfg, tok.vocab_size), tok, tcfg, train, tmp_path / "a.pt",
                   progress=False).train()
    onnx = export_onnx(path)
    a = Generator.load(onnx, backend="onnx").generate("regen und schnee", seed=2)
    b = Generator.load(path, backend="torch").generate("regen und schnee", seed=2)
    assert float(np.abs(a.joints - b.joints).max()) <= 1e-4
