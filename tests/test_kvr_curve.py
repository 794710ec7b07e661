"""scripts/kvr_curve.py's mechanics on a tiny run: train.py's snapshots, raw scoring of each
(the network's frames without clean-up or rest ends), the ground-truth ceiling, JSON + plot.
Nothing here says what a real run learns (docs/evaluation.md has the measured curve)."""
from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from file_modules import load_script



def _module():
    return load_script("kvr_curve.py", "signgen_kvr_curve")


@pytest.fixture(scope="module")
def curve(shared_data: Path, tmp_path_factory: pytest.TempPathFactory):
    module = _module()
    run_dir = tmp_path_factory.mktemp("curve") / "run"
    argv = ["--run-dir", str(run_dir), "--preset", "tiny", "--epochs", "3", "--save-epochs",
            "0,1,3", "--sources", "phoenix14t", "--shared", str(shared_data),
            "--out", str(run_dir / "curve.json"), "--plot", str(run_dir / "curve.svg"),
            "--no-pose-clips", "--max-sequences", "4"]
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):  # the tiny run is trained once for every test
        assert module.main(argv) == 0
    return module, run_dir, argv, stdout.getvalue()


def test_curve_trains_scores_every_snapshot_and_ends_with_json(curve) -> None:
    module, run_dir, argv, stdout = curve
    result = json.loads(stdout.strip().splitlines()[-1])
    assert result == json.loads((run_dir / "curve.json").read_text(encoding="utf-8"))
    assert (run_dir / "curve.svg").read_text(encoding="utf-8").lstrip().startswith("<?xml")
    points = result["points"]
    assert [p["epoch"] for p in points] == [0, 1, 3]
    steps = [p["steps"] for p in points]
    assert steps[0] == 0 and all(b > a for a, b in zip(steps, steps[1:]))
    assert [p["stage"] for p in points] == [0, 1, 3]  # tiny: stage 1 = epochs 0-1, then 3
    for p in points:
        for key in ("kvr", "kvr_phoenix14t", "angle_viol_pct"):
            assert 0.0 <= p[key] <= 100.0, (key, p[key])
        for key in ("bone_dev_pct", "bone_dev_pct_phoenix14t", "ras", "ras_self", "dtw_mje"):
            assert math.isfinite(p[key]), key
        assert p["bone_dev_pct"] > 0.0  # an untrained or barely trained net is never exact
        assert -1.0 <= p["ras"] <= 1.0 and p["dtw_mje"] > 0.0 and p["frames"] > 0
        assert p["sequences_phoenix14t"] == 5  # the PHOENIX14T test split, 3-D only
        assert 0.0 <= p["bone_rule_pct"] <= 100.0 and 0.0 <= p["angle_rule_pct"] <= 100.0
        assert p["kvr"] <= min(p["bone_rule_pct"], p["angle_rule_pct"]) + 1e-9
        assert 0.0 <= p["bones_off"] <= p["bones_seen"] <= 47.0
        assert 0.0 <= p["rec_kvr_phoenix14t"] <= 100.0 and math.isfinite(p["rec_bone_dev_pct"])
        assert 0.0 <= p["rec_bones_off_phoenix14t"] <= 47.0
    gt = result["ground_truth"]
    # the targets' own KVR: PHOENIX14T test 63.8 %, train 73.9 % (docs/evaluation.md)
    assert gt["test"]["kvr_phoenix14t"] == pytest.approx(63.8, abs=0.5)
    assert gt["train"]["kvr_phoenix14t"] == pytest.approx(73.9, abs=0.5)
    assert gt["test"]["dtw_mje"] == 0.0 and gt["test"]["ras"] == pytest.approx(1.0)
    assert result["run"]["test_sequences"] == 5 and result["run"]["train_wall_s"] > 0


def test_curve_scores_the_raw_network_output(curve, capsys) -> None:
    """A point's figures are those of generate(cleanup=False, rest=False), recomputed here
    with the metric functions directly; --score-only re-scores the same snapshots alike."""
    from signgen.model import data
    from signgen.model.eval import metrics as M
    from signgen.model.inference import Generator

    module, run_dir, argv, _ = curve
    assert module.main([*argv[:2], "--score-only", "--sources", "phoenix14t",
                        "--shared", argv[argv.index("--shared") + 1]]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["run"]["save_epochs"] == [0, 1, 3] and "train_wall_s" not in result["run"]
    first = json.loads((run_dir / "curve.json").read_text(encoding="utf-8"))["points"]
    for a, b in zip(first, result["points"]):
        assert a["bone_dev_pct"] == pytest.approx(b["bone_dev_pct"], rel=1e-6)
    test = [s for s in data.load_corpus(argv[argv.index("--shared") + 1],
                                        sources=("phoenix14t",))["test"]]
    gen = Generator.load(run_dir / "run_e0003.pt", backend="torch")
    raw = [gen.generate(s.text, language=s.meta.get("language", "auto"), seed=0,
                        cleanup=False, rest=False) for s in test]
    point = result["points"][-1]
    assert point["bone_dev_pct"] == pytest.approx(
        np.mean([M.bone_deviation_pct(o.joints, o.mask) for o in raw]), rel=1e-6)
    assert point["frames"] == sum(o.num_frames for o in raw)
    cleaned = gen.generate(test[0].text, language="de", seed=0, rest=False)
    assert M.bone_deviation_pct(cleaned.joints, cleaned.mask) < \
        M.bone_deviation_pct(raw[0].joints, raw[0].mask)  # so the raw path is not cleaned


def test_curve_refuses_options_it_sets_itself(curve) -> None:
    module, run_dir, _, _ = curve
    with pytest.raises(SystemExit):
        module.main(["--run-dir", str(run_dir), "--state-dir", "elsewhere"])
