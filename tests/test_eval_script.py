"""scripts/evaluate.py end to end on a few real test sequences, with a real (untrained, tiny)
generator checkpoint for the HLC checks."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from file_modules import load_script



def _evaluate_module():
    return load_script("evaluate.py", "signgen_evaluate_script")


def _tiny_checkpoint(path: Path) -> Path:
    from signgen.model.checkpoint import build_payload, save_checkpoint
    from signgen.model.config import tiny_model
    from signgen.model.generator import SignGenerator
    from signgen.model.text import Tokenizer

    tok = Tokenizer.build(["regen und schnee im norden", "wind"], mode="char")
    torch.manual_seed(0)
    model = SignGenerator(tiny_model(), tok.vocab_size)
    return save_checkpoint(path, build_payload(model, tok.to_dict()))


@pytest.mark.slow
def test_evaluate_script_writes_one_entry_per_method(shared_data: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture) -> None:
    module = _evaluate_module()
    out = tmp_path / "eval.json"
    code = module.main(["--shared", str(shared_data), "--max-sequences", "3", "--pt-steps", "5",
                        "--fgd-steps", "20", "--p2t-steps", "30",
                        "--cache-dir", str(tmp_path / "cache"),
                        "--checkpoint", str(tmp_path / "none.pt"), "--ablation-checkpoints",
                        f"no_mi={tmp_path / 'absent.pt'}", "--out", str(out)])
    assert code == 0
    result = json.loads(out.read_text(encoding="utf-8"))
    methods = result["methods"]
    assert {"ground_truth", "nearest_neighbour", "progressive_transformers", "ours",
            "ablation_no_mi"} <= set(methods) and "ablation_no_kals" not in methods
    gt = methods["ground_truth"]
    assert gt["dtw_mje"] == 0.0 and gt["fgd"] == pytest.approx(0.0, abs=1e-6)
    assert gt["ras"] == pytest.approx(1.0)
    for name in ("nearest_neighbour", "progressive_transformers"):
        row = methods[name]
        for key in ("dtw_mje", "fgd", "jerk_x1e2", "kvr", "ras", "bleu1", "bleu4", "rouge_l",
                    "bleu1_retrieval", "bleu4_retrieval", "rouge_l_retrieval", "fps",
                    "latency_ms"):
            assert isinstance(row[key], float), (name, key)
        assert row["dtw_mje"] > 0.0 and 0.0 <= row["kvr"] <= 100.0
        assert set(row["by_dataset"]) == {"phoenix14t"}  # the first three test sequences
    assert "missing checkpoint" in methods["ours"]["status"]
    assert len(methods["nearest_neighbour"]["per_sequence"]["dtw_mje"]) == 3
    assert result["paired_t_tests"]["reference"] is None  # no generator checkpoint given
    assert "missing checkpoint" in methods["ablation_no_mi"]["status"]
    assert "--no-mi" in methods["ablation_no_mi"]["status"]
    assert (tmp_path / "cache" / "fgd_ae.pt").exists()
    bt = result["meta"]["back_translation"]
    assert Path(bt["cache"]).exists() and Path(bt["cache"]).name.startswith("pose_to_text_")
    assert 0 < bt["train_sentences"] <= bt["train_sequences"]
    assert set(bt["shuffled_control"]) == {"bleu1", "bleu2", "bleu3", "bleu4", "rouge_l"}
    for key in ("bleu1", "rouge_l", "bleu1_retrieval", "rouge_l_retrieval"):
        assert 0.0 <= gt[key] <= 100.0, key
    table = capsys.readouterr().out
    assert "ground_truth" in table and "progressive_transformers" in table


def test_checkpoint_rows_read_the_hlc(shared_data: Path, tmp_path: Path) -> None:
    from signgen.model import data
    from signgen.model.eval.backtranslate import RetrievalBackTranslator
    from signgen.model.eval.fgd import FGD

    module = _evaluate_module()
    checkpoint = _tiny_checkpoint(tmp_path / "tiny.pt")
    corpus = data.load_corpus(shared_data, sources=("phoenix14t",))
    test = corpus["test"][:3]
    checks = module.checkpoint_checks(checkpoint, test)
    assert checks["hsic"] >= 0.0
    assert 0.0 <= checks["channel_swap"]["bones_within_tol_of_A"] <= 1.0
    fgd = FGD.train(corpus["train"], steps=5)
    row = module.evaluate_checkpoint("ours", checkpoint, "torch", test, fgd,
                                     RetrievalBackTranslator(corpus["train"]))
    assert row["checkpoint"] == str(checkpoint) and "hsic" in row
    # with model.inference present the generation metrics are there too, else it says why
    assert "dtw_mje" in row or "generation unavailable" in row["status"]


def test_data_root_and_broken_checkpoint(shared_data: Path, tmp_path: Path) -> None:
    module = _evaluate_module()
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    out = tmp_path / "eval.json"
    code = module.main(["--shared", str(tmp_path / "no-shared-here"), "--sources", "",
                        "--data-root", f"phoenix14t={shared_data / 'phoenix14t_pt50'}",
                        "--max-sequences", "2", "--baselines", "nearest_neighbour",
                        "--fgd-steps", "5", "--p2t-steps", "5",
                        "--cache-dir", str(tmp_path / "cache"), "--checkpoint", str(broken),
                        "--out", str(out)])
    assert code == 0
    result = json.loads(out.read_text(encoding="utf-8"))
    assert result["meta"]["test_sequences"] == 2
    assert set(result["meta"]["corpus"]["train"]) == {"phoenix14t"}
    assert "progressive_transformers" not in result["methods"]
    # an unreadable checkpoint is reported in its row, the others are still scored
    assert "status" in result["methods"]["ours"] and "dtw_mje" not in result["methods"]["ours"]
    assert result["methods"]["nearest_neighbour"]["dtw_mje"] > 0.0
