"""Raw KVR (and the other kinematic scores) of one training run against its training steps.

    .venv/bin/python scripts/kvr_curve.py --run-dir runs/curve/full [--preset bundled]
        [--epochs 400] [--save-epochs 0,20,40,80,120,200,280,340,370,400 | --points 9]
        [--test-sources phoenix14t,dgs_corpus] [--score-only] [--threads 1]
        [--out out/kvr_curve.json] [TRAIN OPTIONS, e.g. --no-kals --sources phoenix14t
        --no-pose-clips --seed 1]

Trains one run with scripts/train.py (unknown options go to it), which saves the EMA weights
after each listed epoch as <run-dir>/run_e<epoch>.pt; then scores every snapshot found there
on the test split the way scripts/evaluate.py scores `ours_raw`: the network's own frames,
no clean-up (cleanup=False), no rest-pose ends (rest=False), with evaluate.py's metric code
(per_sequence_scores). --score-only skips the training and scores the snapshots already in
--run-dir. The ground truth's own scores (test split and the training targets, per data set)
are reported beside the curve as the ceiling.

Prints a table (stderr carries the trainer's output) and, as the last stdout line, JSON:
{"run": {...}, "points": [{"epoch", "steps", "stage", "kvr", "kvr_<dataset>", "bone_dev_pct",
"bone_dev_pct_<dataset>", "angle_viol_pct", "ras", "ras_self", "dtw_mje", and KVR's rules
apart (model.eval.metrics.kvr_rules): "bone_rule_pct", "angle_rule_pct", "bones_off" (of
which "bones_off_hands" of the 40 finger/palm bones, "bones_off_body" of the 7 others), and
"rec_kvr", "rec_bone_dev_pct", "rec_bones_off": the same scores of the snapshot's HLC
reconstruction of the true test sequences (the decoder given the right codes), and
"per_sequence" lists (test order) for paired tests between runs}],
"ground_truth": {"test": {...}, "train": {...}}, "wall_s": ...}.
--plot PATH (.svg/.png) draws raw KVR, bone deviation and bones off against steps for this run
and for the runs of any --plot-with JSON files (matplotlib).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from signgen.model import data  # noqa: E402
from signgen.model.checkpoint import load_checkpoint, model_from_payload  # noqa: E402
from signgen.model.config import TrainConfig, preset  # noqa: E402
from signgen.model.eval import metrics as M  # noqa: E402
from signgen.model.eval import model_checks  # noqa: E402
from signgen.model.eval.reconstruction import reconstruct  # noqa: E402
from signgen.model.trainer import stage_of  # noqa: E402

STEM = "run"
COLUMNS = ("kvr", "bone_dev_pct", "angle_viol_pct", "ras", "ras_self", "dtw_mje")
RULES = ("bone_rule_pct", "angle_rule_pct", "bones_off", "bones_off_hands", "bones_off_body",
         "bones_seen")  # metrics.kvr_rules
RESERVED = ("--out", "--state-dir", "--save-epochs", "--epochs", "--preset", "--threads",
            "--resume")


evaluate = signgen_bootstrap.load_script("evaluate.py")


def default_epochs(epochs: int, points: int, tcfg: TrainConfig) -> list[int]:
    """`points` epochs spread over [0, epochs] plus the stage ends (where the trained part of
    the network changes)."""
    spread = np.linspace(0, epochs, max(points, 2)).round().astype(int).tolist()
    ends = [round(tcfg.stage1_end * epochs), round(tcfg.stage2_end * epochs)]
    return sorted({e for e in spread + ends if 0 <= e <= epochs})


def snapshots(run_dir: Path) -> list[tuple[int, Path]]:
    """(epoch, path) of every run_e<epoch>.pt in run_dir, by epoch."""
    found = []
    for path in run_dir.glob(f"{STEM}_e*.pt"):
        match = re.fullmatch(rf"{STEM}_e(\d+)\.pt", path.name)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


def train(run_dir: Path, preset_name: str, epochs: int, save: list[int], threads: int,
          extra: list[str]) -> dict:
    """scripts/train.py for one run; its stdout (the JSON report) goes to stderr."""
    argv = ["--preset", preset_name, "--epochs", str(epochs), "--out", str(run_dir / f"{STEM}.pt"),
            "--state-dir", str(run_dir), "--save-epochs", ",".join(map(str, save)),
            "--threads", str(threads), "--no-progress", *extra]
    print("train.py " + " ".join(argv), file=sys.stderr)
    with contextlib.redirect_stdout(sys.stderr):
        code = signgen_bootstrap.load_script("train.py").main(argv)
    if code:
        raise SystemExit(f"scripts/train.py failed with exit code {code}")
    return {"train_argv": argv}


def scores(outputs: list, test: list) -> dict[str, list[float]]:
    """evaluate.per_sequence_scores (KVR, bone deviation, ...) + KVR's two rules apart."""
    per_seq = evaluate.per_sequence_scores(outputs, test)
    rules = [M.kvr_rules(o.joints, o.mask) for o in outputs]
    per_seq.update({k: [r[k] for r in rules] for k in RULES})
    return per_seq


def summarise(per_seq: dict[str, list[float]], seqs: list) -> dict[str, Any]:
    """Means overall and per data set of `scores`' lists."""
    row: dict[str, Any] = {k: float(np.mean(per_seq[k])) for k in COLUMNS + RULES}
    for name, means in evaluate.means_by_dataset(per_seq, seqs).items():
        for key in ("kvr", "bone_dev_pct", "angle_viol_pct", *RULES):
            row[f"{key}_{name}"] = means[key]
        row[f"sequences_{name}"] = means["sequences"]
    return row


def reconstruction_scores(payload: dict, path: Path, test: list) -> dict[str, float]:
    """The HLC tokenizer's reconstruction of each true test sequence (encode -> quantise ->
    decode, no text): KVR, bone deviation and bones off of the decoder fed the right codes.
    Keys rec_*. Separates what the tokenizer/decoder can output from what the text -> code
    predictor picks."""
    model = model_from_payload(payload, path)
    rows = []
    for seq in test:
        joints = reconstruct(model, seq)
        rules = M.kvr_rules(joints, seq.mask)
        rows.append({"kvr": 100.0 * M.kvr(joints, seq.mask),
                     "bone_dev_pct": M.bone_deviation_pct(joints, seq.mask),
                     **{k: rules[k] for k in ("bones_off", "bones_off_hands", "bones_off_body")}})
    out = {f"rec_{k}": float(np.mean([r[k] for r in rows])) for k in rows[0]}
    for name in sorted({s.meta.get("dataset", "?") for s in test}):
        idx = [i for i, s in enumerate(test) if s.meta.get("dataset", "?") == name]
        for k in rows[0]:
            out[f"rec_{k}_{name}"] = float(np.mean([rows[i][k] for i in idx]))
    return out


def score_snapshot(path: Path, test: list) -> dict[str, Any]:
    """Raw network output (no clean-up, no rest ends) of one snapshot on `test`, and its
    tokenizer's reconstruction of the true sequences (rec_*)."""
    payload = load_checkpoint(path)
    trained = payload.get("trained_on") or {}
    epoch = int(trained.get("epochs", 0))
    tcfg = TrainConfig.from_dict(payload.get("train_config") or {})
    generator = evaluate.Configured(evaluate.load_ours(path, "torch"), rest=False, cleanup=False)
    texts = [s.text for s in test]
    langs = [s.meta.get("language", "auto") for s in test]
    outputs, _ = model_checks.time_generation(generator, texts, langs)
    row = {"epoch": epoch, "steps": int(trained.get("steps", 0)),
           "stage": stage_of(epoch - 1, tcfg) if epoch > 0 else 0,  # 0 = initial weights
           "frames": int(sum(o.num_frames for o in outputs)), "checkpoint": str(path)}
    per_seq = scores(outputs, test)
    row.update(summarise(per_seq, test))
    row.update(reconstruction_scores(payload, path, test))
    row["per_sequence"] = {k: [float(x) for x in per_seq[k]]  # for paired tests between runs
                           for k in ("kvr", "bone_dev_pct", "bones_off", "angle_viol_pct")}
    return row


def split(corpus: dict, sources: tuple[str, ...], name: str) -> list:
    """A split's 3-D sequences from `sources` (2-D How2Sign clips are never scored, as in
    evaluate.py)."""
    return [s for s in corpus[name]
            if not s.meta.get("is_2d") and s.meta.get("dataset") in sources]


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.2f}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def print_table(points: list[dict], ground_truth: dict[str, dict]) -> None:
    datasets = sorted({k[len("kvr_"):] for p in [*points, *ground_truth.values()]
                       for k in p if k.startswith("kvr_")})
    cols = (["kvr"] + [f"kvr_{d}" for d in datasets] + ["bone_rule_pct", "angle_rule_pct"]
            + ["bone_dev_pct"] + [f"bone_dev_pct_{d}" for d in datasets]
            + [f"bones_off_{d}" for d in datasets] + ["bones_off_hands", "bones_off_body"]
            + list(COLUMNS[2:])
            + ["rec_kvr"] + [f"rec_kvr_{d}" for d in datasets]
            + [f"rec_bones_off_{d}" for d in datasets] + ["rec_bones_off_hands"])
    head = ["steps", "epoch", "stage"] + cols
    print(" | ".join(head))
    for row in points:
        print(" | ".join(_fmt(row.get(c, "-")) for c in head))
    for name, row in ground_truth.items():
        print(" | ".join([f"ground truth ({name})", "-", "-"]
                         + [_fmt(row.get(c, "-")) for c in cols]))


def plot(results: list[dict], path: Path) -> Path:
    """Raw KVR, mean bone deviation and bones off per frame against steps, one line per run
    (dashed: that run's test ground truth)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    keys = ("kvr", "bone_dev_pct", "bones_off")
    fig, axes = plt.subplots(1, len(keys), figsize=(12, 3.3))
    for res in results:
        label = res["run"].get("label") or Path(res["run"]["run_dir"]).name
        steps = [p["steps"] for p in res["points"]]
        gt = res["ground_truth"].get("test", {})
        for ax, key in zip(axes, keys):
            line, = ax.plot(steps, [p.get(key, np.nan) for p in res["points"]], marker="o",
                            ms=3, label=label)
            if key in gt:
                ax.axhline(gt[key], ls="--", lw=0.8, color=line.get_color())
    axes[0].set_ylabel("raw KVR % (test)")
    axes[1].set_ylabel("mean bone deviation %")
    axes[2].set_ylabel("bones > 5 % off, per frame")
    for ax in axes:
        ax.set_ylim(bottom=0)
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, title="dashed: ground truth", title_fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--preset", default="bundled")
    ap.add_argument("--epochs", type=int, default=None, help="default: the preset's")
    ap.add_argument("--save-epochs", default=None, help="default: --points spread + stage ends")
    ap.add_argument("--points", type=int, default=9)
    ap.add_argument("--stage-ends", default=None, help="passed to train.py (e.g. 0.3,0.85)")
    ap.add_argument("--sources", default=",".join(("phoenix14t", "dgs_corpus", "how2sign")),
                    help="corpora to train on (passed to train.py)")
    ap.add_argument("--test-sources", default=None,
                    help="corpora whose test split is scored (default: --sources)")
    ap.add_argument("--shared", default=None)
    ap.add_argument("--score-only", action="store_true")
    ap.add_argument("--label", default=None, help="name of this run in the plot")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--plot", default=None, help="SVG/PNG of the curve(s)")
    ap.add_argument("--plot-with", nargs="*", default=[], help="other runs' JSON for --plot")
    args, extra = ap.parse_known_args(argv)
    for option in extra:
        if option.split("=", 1)[0] in RESERVED:
            ap.error(f"{option} is set by kvr_curve.py itself")
    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    run_dir = Path(args.run_dir)
    _, tcfg = preset(args.preset)
    epochs = args.epochs or tcfg.epochs
    if args.stage_ends:  # the schedule's stage ends, for the default snapshot epochs
        tcfg.stage1_end, tcfg.stage2_end = map(float, args.stage_ends.split(","))
        extra = [*extra, "--stage-ends", args.stage_ends]
    save = (sorted({int(x) for x in args.save_epochs.split(",")}) if args.save_epochs
            else default_epochs(epochs, args.points, tcfg))
    sources = tuple(x.strip() for x in args.sources.split(",") if x.strip())
    run: dict[str, Any] = {"run_dir": str(run_dir), "preset": args.preset, "epochs": epochs,
                           "save_epochs": save, "sources": list(sources), "train_options": extra,
                           "label": args.label, "torch_threads": args.threads}
    if args.shared:
        extra = [*extra, "--shared", args.shared]
    if not args.score_only:
        t0 = time.perf_counter()
        run.update(train(run_dir, args.preset, epochs, save, args.threads,
                         [*extra, "--sources", ",".join(sources)]))
        run["train_wall_s"] = round(time.perf_counter() - t0, 1)
    found = snapshots(run_dir)
    if not found:
        raise SystemExit(f"no snapshots {STEM}_e*.pt in {run_dir}")
    if args.score_only:  # what is there, not what a new run would save
        run["save_epochs"] = [epoch for epoch, _ in found]
        run["epochs"] = found[-1][0]
    test_sources = tuple(x.strip() for x in (args.test_sources or args.sources).split(",")
                         if x.strip())
    corpus = data.load_corpus(args.shared, sources=tuple(dict.fromkeys(sources + test_sources)))
    test = split(corpus, test_sources, "test")
    train_seqs = split(corpus, sources, "train")
    if not test:
        raise SystemExit(f"no 3-D test sequence in {test_sources}")
    run.update(test_sources=list(test_sources), test_sequences=len(test))
    t0 = time.perf_counter()
    points = []
    for epoch, path in found:
        points.append(score_snapshot(path, test))
        print(f"  scored {path.name}: raw KVR {points[-1]['kvr']:.2f} %, bone deviation "
              f"{points[-1]['bone_dev_pct']:.2f} %", file=sys.stderr)
    run["score_wall_s"] = round(time.perf_counter() - t0, 1)
    ground_truth = {"test": summarise(scores(test, test), test),
                    "train": summarise(scores(train_seqs, train_seqs), train_seqs)}
    result = {"run": run, "points": points, "ground_truth": ground_truth,
              "wall_s": round(time.perf_counter() - started, 1)}
    print_table(points, ground_truth)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1), encoding="utf-8")
    if args.plot:
        others = [json.loads(Path(p).read_text(encoding="utf-8")) for p in args.plot_with]
        print(f"wrote {plot([result, *others], Path(args.plot))}", file=sys.stderr)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
