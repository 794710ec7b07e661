"""A local Hugging Face text encoder end to end, with no download: a tiny random BERT written
to tmp_path, scripts/train.py --hf-text-encoder on 3 real PHOENIX sentences, the checkpoint,
Generator(backend="torch"), and the errors for bad folders. Skips only without transformers."""
from __future__ import annotations

import json
import os
import shutil
import string
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

transformers = pytest.importorskip("transformers")

from signgen.core.skeleton import NUM_JOINTS  # noqa: E402
from signgen.model.checkpoint import load_checkpoint, model_from_payload  # noqa: E402
from signgen.model.config import preset  # noqa: E402
from signgen.model.data import load_corpus  # noqa: E402
from signgen.model.generator import SignGenerator  # noqa: E402
from signgen.model.inference import Generator, GeneratorError  # noqa: E402
from signgen.model.text_encoder import (HF_PREFIX, HFEncoderError, HFTextEncoder,  # noqa: E402
                                        HFTokenizer)

ROOT = Path(__file__).resolve().parents[1]
SPECIALS = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"]
CHARS = list(string.ascii_lowercase + string.digits) + list("äöüß.,?!-\"/'")


def write_tiny_bert(folder: Path) -> Path:
    """Random 1-layer BERT (hidden 32) + a character WordPiece vocabulary, saved like a hub
    folder (config.json, model.safetensors, vocab.txt, tokenizer files)."""
    folder.mkdir(parents=True, exist_ok=True)
    vocab = SPECIALS + CHARS + ["##" + c for c in CHARS]
    (folder / "vocab.txt").write_text("\n".join(vocab) + "\n", encoding="utf-8")
    tok = transformers.BertTokenizerFast(vocab_file=str(folder / "vocab.txt"),
                                         do_lower_case=True, strip_accents=False)
    tok.save_pretrained(str(folder))
    torch.manual_seed(0)
    cfg = transformers.BertConfig(vocab_size=len(vocab), hidden_size=32, num_hidden_layers=1,
                                  num_attention_heads=2, intermediate_size=64,
                                  max_position_embeddings=128)
    transformers.BertModel(cfg).save_pretrained(str(folder))
    return folder


def run_train(bert: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "scripts" / "train.py"), "--preset", "tiny",
           "--epochs", "3", "--stage-ends", "0.34,0.67", "--batch-size", "3",
           "--max-sequences", "3", "--threads", "2", "--device", "cpu", "--no-progress",
           "--out", str(out), "--state-dir", str(out.parent / "state"),
           "--hf-text-encoder", str(bert), *extra]
    env = dict(os.environ, HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1")
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path, dict]:
    root = tmp_path_factory.mktemp("hf")
    bert = write_tiny_bert(root / "tiny-bert")
    out = root / "hf.pt"
    proc = run_train(bert, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    return bert, out, report


def test_train_records_folder_and_keeps_frozen_weights_out(trained, shared_data) -> None:
    bert, out, report = trained
    # 3 sequences, batch 3: 1 step per epoch, + 1 pose-clip batch in the 1 stage-1 epoch
    assert report["train_sequences"] == 3
    assert report["steps"] == 3 + 1
    payload = load_checkpoint(out)
    cfg = payload["config"]
    assert cfg["hf_text_encoder"] == str(bert.resolve()) and cfg["hf_finetune"] is False
    assert payload["hf_text_encoder"]["weights_in_checkpoint"] is False
    assert len(payload["hf_text_encoder"]["fingerprint"]) == 64
    assert payload["tokenizer"]["format"] == "signgen-hf-tokenizer"
    assert payload["tokenizer"]["path"] == str(bert.resolve())
    # frozen encoder: its weights stay in the folder, the projection is trained and saved
    assert not any(k.startswith(HF_PREFIX) for k in payload["state_dict"])
    assert "text_encoder.proj.weight" in payload["state_dict"]
    assert payload["state_dict"]["text_encoder.proj.weight"].shape == (32, 32)
    # trained on the first 3 training sequences: real PHOENIX14T sentences
    phoenix = load_corpus(shared_data, sources=("phoenix14t",))["train"][:3]
    assert payload["trained_on"]["train_frames"] == sum(s.joints.shape[0] for s in phoenix)
    # the frozen BERT weights are exactly the folder's after training
    model = model_from_payload(payload, out)
    ref = transformers.BertModel.from_pretrained(str(bert), local_files_only=True)
    for k, v in ref.state_dict().items():
        assert torch.equal(model.text_encoder.model.state_dict()[k], v), k
    assert report["trainable_params"] < report["params"]


def test_generator_torch_generates_deterministically(trained) -> None:
    bert, out, _ = trained
    gen = Generator.load(out, backend="torch")
    assert gen.backend.name == "torch" and isinstance(gen.tokenizer, HFTokenizer)
    ids = gen.tokenizer.encode("guten morgen")
    hf = gen.tokenizer.hf
    assert ids[0] == hf.cls_token_id and ids[-1] == hf.sep_token_id
    assert hf.unk_token_id not in ids
    a = gen.generate("und nun die wettervorhersage", language="de", seed=3)
    b = gen.generate("und nun die wettervorhersage", language="de", seed=3)
    c = gen.generate("und nun die wettervorhersage", language="de", seed=4)
    assert a.joints.ndim == 3 and a.joints.shape[1:] == (NUM_JOINTS, 3)
    assert a.joints.shape[0] >= 8 and np.isfinite(a.joints).all()
    np.testing.assert_array_equal(a.joints, b.joints)
    assert a.joints.shape != c.joints.shape or not np.array_equal(a.joints, c.joints)
    assert a.meta["backend"] == "torch" and a.meta["oov"] == []
    # 'auto' picks torch (no .onnx for it); 'onnx' refuses it clearly
    assert Generator.load(out).backend.name == "torch"
    with pytest.raises(GeneratorError, match="Hugging Face text encoder.*torch"):
        Generator.load(out, backend="onnx")
    # characters outside the BERT vocabulary are reported, not silently dropped
    assert "ж" in gen.generate("guten ж morgen", seed=0).meta["oov"]


def test_moved_folder_is_named_and_can_be_pointed_to(trained, tmp_path) -> None:
    bert, out, _ = trained
    ckpt = tmp_path / "moved.pt"
    moved = tmp_path / "bert-elsewhere"
    shutil.copy(out, ckpt)
    shutil.copytree(bert, moved)
    payload = load_checkpoint(ckpt)
    payload["config"]["hf_text_encoder"] = str(tmp_path / "gone")
    payload["tokenizer"]["path"] = str(tmp_path / "gone")
    torch.save(payload, ckpt)
    with pytest.raises(GeneratorError, match="gone.*not found"):
        Generator.load(ckpt, backend="torch")
    ref = Generator.load(out, backend="torch").generate("guten morgen", seed=1)
    again = Generator.load(ckpt, backend="torch", text_encoder_dir=moved)
    np.testing.assert_array_equal(again.generate("guten morgen", seed=1).joints, ref.joints)
    # another model in the folder (different config) is refused, not silently used
    cfg = json.loads((moved / "config.json").read_text())
    cfg["layer_norm_eps"] = 1e-5
    (moved / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(GeneratorError, match="not the model it was trained with"):
        Generator.load(ckpt, backend="torch", text_encoder_dir=moved)


def test_bad_folders_give_clear_errors(tmp_path) -> None:
    mcfg, _ = preset("tiny")
    mcfg.hf_text_encoder = str(tmp_path / "missing")
    with pytest.raises(HFEncoderError, match="missing.*folder not found"):
        SignGenerator(mcfg, 10)
    empty = tmp_path / "not-a-model"
    empty.mkdir()
    (empty / "notes.txt").write_text("hello")
    with pytest.raises(HFEncoderError, match="not-a-model.*no config.json"):
        HFTextEncoder(mcfg, str(empty))
    (empty / "config.json").write_text(json.dumps({"foo": 1}))
    with pytest.raises(HFEncoderError, match="not-a-model.*cannot load"):
        HFTextEncoder(mcfg, str(empty))
    with pytest.raises(HFEncoderError, match="not-a-model.*tokenizer"):
        HFTokenizer(empty)
    # the CLI stops before training, naming the folder
    proc = run_train(tmp_path / "missing", tmp_path / "x.pt")
    assert proc.returncode == 2 and "missing" in proc.stderr and "not found" in proc.stderr
    proc = run_train(empty, tmp_path / "x.pt")
    assert proc.returncode == 2 and "not-a-model" in proc.stderr
    assert not (tmp_path / "x.pt").exists()


@pytest.mark.slow
def test_finetune_stores_encoder_weights(tmp_path) -> None:
    bert = write_tiny_bert(tmp_path / "tiny-bert")
    out = tmp_path / "ft.pt"
    proc = run_train(bert, out, "--hf-finetune")
    assert proc.returncode == 0, proc.stderr[-3000:]
    payload = load_checkpoint(out)
    assert payload["config"]["hf_finetune"] is True
    assert payload["hf_text_encoder"]["weights_in_checkpoint"] is True
    keys = [k for k in payload["state_dict"] if k.startswith(HF_PREFIX)]
    assert keys
    ref = transformers.BertModel.from_pretrained(str(bert), local_files_only=True).state_dict()
    changed = [k for k in keys if k[len(HF_PREFIX):] in ref
               and ref[k[len(HF_PREFIX):]].is_floating_point()
               and not torch.equal(payload["state_dict"][k], ref[k[len(HF_PREFIX):]])]
    assert changed  # fine-tuning moved the encoder's own weights
    gen = Generator.load(out, backend="torch")
    seq = gen.generate("guten morgen", seed=0)
    assert seq.joints.shape[1:] == (NUM_JOINTS, 3) and np.isfinite(seq.joints).all()
