"""The shipped model: model/assets/bundled.pt + bundled.onnx."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io.skels import read_skels
from signgen.model.inference import BUNDLED, Generator

ROOT = Path(__file__).resolve().parents[1]


def test_bundled_files_exist_and_fit_the_size_budget() -> None:
    for path in (BUNDLED, BUNDLED.with_suffix(".onnx")):
        assert path.is_file(), f"{path} is missing (scripts/train.py + scripts/export_onnx.py)"
        assert path.stat().st_size <= 30 * 2 ** 20


def test_default_load_is_onnx_and_reports_its_training() -> None:
    gen = Generator.load()
    info = gen.info
    assert info["backend"] == "onnx" and info["config"] == "bundled"
    assert info["trained_on"]["train_sequences"] >= 20
    assert info["vocabulary_size"] > 20


def test_memorised_training_sentence_has_its_length(shared_data) -> None:
    seq = read_skels(shared_data / "phoenix14t_pt50" / "train.skels")[0]
    out = Generator.load().generate(seq.text, language="de")
    signing = out.num_frames - sum(out.meta["rest_frames"])  # without the eased rest ends
    assert abs(signing - seq.num_frames) <= 0.2 * seq.num_frames
    assert np.isfinite(out.joints).all()


@pytest.mark.slow
def test_bundled_onnx_matches_torch_on_test_sentences(shared_data) -> None:
    texts = (shared_data / "phoenix14t_pt50" / "test.text").read_text(encoding="utf-8")
    ort, ref = Generator.load(backend="onnx"), Generator.load(backend="torch")
    for text in texts.splitlines()[:2]:
        a, b = ort.generate(text, seed=3), ref.generate(text, seed=3)
        assert a.num_frames == b.num_frames
        assert float(np.abs(a.joints - b.joints).max()) <= 1e-4


def test_onnx_inference_runs_without_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"  # any `import torch` now fails
        f"sys.path.insert(0, {str(ROOT)!r})\n"
        "import signgen_bootstrap; signgen_bootstrap.load_package()\n"
        "from signgen.model.inference import Generator\n"
        "seq = Generator.load(backend='auto').generate('regen und schnee', seed=1)\n"
        "import json; print(json.dumps([seq.num_frames, seq.meta['backend']]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    frames, backend = json.loads(proc.stdout.strip().splitlines()[-1])
    assert backend == "onnx" and frames >= 8
