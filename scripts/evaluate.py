"""Evaluate SignGen, the ground truth and the baselines on the test splits.

    .venv/bin/python scripts/evaluate.py [--checkpoint model/assets/bundled.pt] [--ablations]
        [--ablation-checkpoints no_mi=runs/no_mi.pt ...] [--data-root phoenix14t=/data/PT ...]
        --out out/eval.json

Prints a table and writes JSON: {"methods": {name: {metric: value, ...}}, "metrics": [...],
"paired_t_tests": {...}, "meta": {...}} with one entry per method (ground_truth, nearest_neighbour,
progressive_transformers, ours, ours_raw = ours without the kinematic clean-up,
ablation_*) and one key per metric:
    dtw_mje    DTW mean joint error vs the test sequence (shoulder widths)
    fgd        Frechet distance of motion-autoencoder features vs the test set
    jerk_x1e2  mean third difference x 100 (per-frame units)
    kvr        kinematic validity rate %, core.kals with the calibrated limits
    bone_dev_pct    mean |bone length / per-sequence median - 1| in %
    angle_viol_pct  share (%) of measured (frame, angle) pairs outside the calibrated limits
    ras_self   Pearson(phase speed, the speed of the method's own output)
    ras        Pearson(phase speed or own speed, true speed)
    bleu1..4, rouge_l   back-translation by a small pose -> text model trained on the training
                        split (model/eval/pose_to_text.py), 0..100
    bleu1..4_retrieval, rouge_l_retrieval   back-translation by DTW retrieval of the nearest
                        training sentence (model/eval/backtranslate.py), 0..100
    fps, latency_ms     generation throughput and text -> first frame time (this machine)
    hsic, channel_swap  from the checkpoint's HLC (ours and ablations)
Per-sequence values (`per_sequence`) feed paired t-tests of every method against ours (or
ablation_full when ours is missing). The FGD autoencoder and the PT baseline are trained on
the training split on first use and
cached under --cache-dir (out/eval_cache), as is the pose -> text model (keyed by a fingerprint
of the training data).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from signgen.core import kinematics as kin  # noqa: E402
from signgen.model import data  # noqa: E402
from signgen.model.baselines.progressive import ProgressiveTransformerBaseline  # noqa: E402
from signgen.model.baselines.retrieval import RetrievalBaseline  # noqa: E402
from signgen.model.eval import metrics as M  # noqa: E402
from signgen.model.eval import model_checks  # noqa: E402
from signgen.model.eval.backtranslate import RetrievalBackTranslator  # noqa: E402
from signgen.model.eval.fgd import FGD, fingerprint  # noqa: E402
from signgen.model.eval.pose_to_text import PoseToText  # noqa: E402

ABLATIONS = ("no_mi", "no_hierarchy", "no_rtp", "no_kals")
METRICS = ("dtw_mje", "fgd", "jerk_x1e2", "kvr", "bone_dev_pct", "angle_viol_pct", "ras",
           "ras_self", "bleu1", "bleu2", "bleu3", "bleu4",
           "rouge_l", "bleu1_retrieval", "rouge_l_retrieval", "fps", "latency_ms", "hsic")
RETRIEVAL_SUFFIX = "_retrieval"


class BackTranslation:
    """Both back-translators: the trained model's scores under bleu1..4/rouge_l, the
    retrieval's under the same names + RETRIEVAL_SUFFIX."""

    def __init__(self, model: PoseToText, retrieval: RetrievalBackTranslator) -> None:
        self.model = model
        self.retrieval = retrieval

    def score(self, generated: list, references: list[str], languages: list[str]
              ) -> dict[str, float]:
        out = self.model.score(generated, references, languages)
        for key, value in self.retrieval.score(generated, references, languages).items():
            out[key + RETRIEVAL_SUFFIX] = value
        return out


def _pairs(values: list[str], what: str) -> dict[str, str]:
    out = {}
    for item in values:
        if "=" not in item:
            raise SystemExit(f"{what} expects NAME=PATH, got {item!r}")
        name, path = item.split("=", 1)
        out[name.strip()] = path.strip()
    return out


def _speed_signal(seq: Any) -> np.ndarray:
    """The method's phase speed when it reports one, else its own joint speed."""
    for key in ("dphi", "phase_speed"):
        value = seq.meta.get(key)
        if value is not None and len(value) > 1:
            return np.asarray(value, dtype=np.float64)
    return kin.speed(seq.joints)


PER_SEQUENCE = ("dtw_mje", "jerk_x1e2", "kvr", "bone_dev_pct", "angle_viol_pct", "ras",
                "ras_self")


def _self_ras(seq: Any) -> float:
    """Pearson of a method's phase speed and the speed of its own output: whether RTP's phase
    runs fast where the generated signing moves (0 when the method reports no phase)."""
    value = seq.meta.get("dphi", seq.meta.get("phase_speed"))
    own = kin.speed(seq.joints)
    if value is None or len(value) < 2 or own.size < 2:
        return 0.0
    return M.pearson(M.resample_1d(np.asarray(value, dtype=np.float64), own.size), own)


class Configured:
    """A generator whose generate() always gets extra keyword arguments (e.g. cleanup=False
    for `ours_raw`, the network without the kinematic clean-up)."""

    def __init__(self, generator: Any, **kwargs: Any) -> None:
        self.generator, self.kwargs = generator, kwargs
        self.model = getattr(generator, "model", None)
        self.info = getattr(generator, "info", {})

    def generate(self, text: str, **kwargs: Any) -> Any:
        return self.generator.generate(text, **{**kwargs, **self.kwargs})


def per_sequence_scores(outputs: list, test: list) -> dict[str, list[float]]:
    """The PER_SEQUENCE metrics of each output against its test sequence (the one definition
    of KVR, bone deviation, ... that every table of the evaluation uses)."""
    return {
        "dtw_mje": [M.dtw_mje(o.joints, t.joints, o.mask, t.mask) for o, t in zip(outputs, test)],
        "jerk_x1e2": [100.0 * M.jerk(o.joints) for o in outputs],
        "kvr": [100.0 * M.kvr(o.joints, o.mask) for o in outputs],
        "bone_dev_pct": [M.bone_deviation_pct(o.joints, o.mask) for o in outputs],
        "angle_viol_pct": [M.angle_violation_pct(o.joints, o.mask) for o in outputs],
        "ras": [M.ras(_speed_signal(o), t.joints) for o, t in zip(outputs, test)],
        "ras_self": [_self_ras(o) for o in outputs],
    }


def means_by_dataset(per_seq: dict[str, list[float]], test: list) -> dict[str, dict[str, float]]:
    """{dataset: {"sequences": n, metric: mean over that data set's test sequences}}."""
    out: dict[str, dict[str, float]] = {}
    for name in sorted({t.meta.get("dataset", "?") for t in test}):
        idx = [i for i, t in enumerate(test) if t.meta.get("dataset", "?") == name]
        out[name] = {"sequences": len(idx),
                     **{k: float(np.mean([v[i] for i in idx])) for k, v in per_seq.items()}}
    return out


def score_outputs(outputs: list, test: list, fgd: FGD,
                  bt: BackTranslation | RetrievalBackTranslator) -> dict:
    langs = [s.meta.get("language", "auto") for s in test]
    per_seq = per_sequence_scores(outputs, test)
    row: dict[str, Any] = {k: float(np.mean(v)) for k, v in per_seq.items()}
    row["fgd"] = max(fgd.distance(outputs, test), 0.0)  # sqrtm round-off can leave -1e-13
    row.update(bt.score(outputs, [t.text for t in test], langs))
    row["by_dataset"] = means_by_dataset(per_seq, test)
    row["per_sequence"] = {k: [float(x) for x in v] for k, v in per_seq.items()}
    return row


def paired_tests(methods: dict[str, dict], reference: str) -> dict[str, dict[str, float]]:
    """Paired t-test p-values (per test sequence) of every method against `reference`."""
    from scipy import stats

    ref = methods[reference].get("per_sequence")
    out: dict[str, dict[str, float]] = {}
    for name, row in methods.items():
        other = row.get("per_sequence")
        if name == reference or not ref or not other:
            continue
        out[name] = {}
        for key in PER_SEQUENCE:
            a, b = np.asarray(ref[key]), np.asarray(other[key])
            if a.size < 2 or np.allclose(a - b, 0.0):
                out[name][key] = 1.0
            else:
                out[name][key] = float(stats.ttest_rel(a, b).pvalue)
    return out


def evaluate_generator(name: str, generator: Any, test: list, fgd: FGD,
                       bt: BackTranslation | RetrievalBackTranslator) -> dict:
    texts = [s.text for s in test]
    langs = [s.meta.get("language", "auto") for s in test]
    outputs, timing = model_checks.time_generation(generator, texts, langs)
    row = score_outputs(outputs, test, fgd, bt)
    row.update(timing)
    print(f"  {name}: {len(outputs)} sequences, {sum(o.num_frames for o in outputs)} frames",
          file=sys.stderr)
    return row


def checkpoint_checks(path: Path, test: list) -> dict:
    """HSIC(Z_s, Z_m) and channel swap from a generator checkpoint's HLC."""
    from signgen.model.checkpoint import load_checkpoint, model_from_payload

    model = model_from_payload(load_checkpoint(path), path)
    return {"hsic": model_checks.latent_hsic(model, test),
            "channel_swap": model_checks.channel_swap_summary(model, test)}


def load_ours(path: Path, backend: str) -> Any:
    from signgen.model.inference import Generator  # the MODEL area's inference API

    return Generator.load(str(path), backend=backend)


def evaluate_checkpoint(name: str, path: Path, backend: str, test: list, fgd: FGD,
                        bt: BackTranslation | RetrievalBackTranslator, raw: bool = False,
                        checks: bool = True) -> dict:
    """raw: the network's output without the kinematic clean-up (cleanup=False). Either way
    without the rest-pose ends (rest=False): those frames are valid by construction and
    would inflate KVR; the scores are of the network's own frames."""
    if not path.is_file():
        return {"status": f"missing checkpoint {path}"}
    row: dict[str, Any] = {"checkpoint": str(path), "cleanup": not raw}
    try:
        generator = Configured(load_ours(path, backend), rest=False,
                               **({"cleanup": False} if raw else {}))
        row.update(evaluate_generator(name, generator, test, fgd, bt))
        row["backend"] = getattr(generator, "info", {}).get("backend", backend)
    except ImportError as exc:
        row["status"] = f"generation unavailable (model.inference: {exc})"
    except Exception as exc:  # noqa: BLE001 - GeneratorError etc.: reported, other rows still count
        row["status"] = f"generation failed: {type(exc).__name__}: {exc}"
    if not checks:
        return row
    try:
        row.update(checkpoint_checks(path, test))
    except Exception as exc:  # noqa: BLE001 - reported in the JSON, the other rows still count
        row["checks_error"] = f"{type(exc).__name__}: {exc}"
    return row


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.3f}" if abs(value) < 100 else f"{value:.1f}"
    return "-" if value is None else str(value)


def print_table(methods: dict[str, dict]) -> None:
    cols = [m for m in METRICS if any(m in row for row in methods.values())]
    width = max(len(n) for n in methods) + 2
    widths = [max(11, len(c) + 2) for c in cols]
    print("method".ljust(width) + "".join(c.rjust(w) for c, w in zip(cols, widths)))
    for name, row in methods.items():
        line = name.ljust(width) + "".join(_fmt(row.get(c)).rjust(w)
                                           for c, w in zip(cols, widths))
        if "status" in row:
            line += f"   ({row['status']})"
        print(line)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", default="model/assets/bundled.pt")
    ap.add_argument("--backend", default="auto", help="auto | onnx | torch")
    ap.add_argument("--ablations", action="store_true",
                    help="also evaluate w/o MI, hierarchy, RTP, KALS (checkpoints from "
                         "--ablation-checkpoints or runs/ablations/NAME.pt)")
    ap.add_argument("--ablation-checkpoints", nargs="*", default=[], metavar="NAME=PATH",
                    help="no_mi, no_hierarchy, no_rtp, no_kals, or any name (e.g. full=PATH, "
                         "the full model on the ablations' schedule); rows ablation_NAME")
    ap.add_argument("--data-root", nargs="*", default=[], metavar="CORPUS=PATH",
                    help="full corpora: phoenix14t, dgs_corpus, how2sign, csl_daily")
    ap.add_argument("--shared", default=None, help="shared data root (default ../shared/data)")
    ap.add_argument("--sources", default="phoenix14t,dgs_corpus,how2sign",
                    help="comma list of shared samples to load ('' = only the --data-root ones)")
    ap.add_argument("--include-2d", action="store_true", help="also score 2-D How2Sign clips")
    ap.add_argument("--split", default="test")
    ap.add_argument("--max-sequences", type=int, default=None)
    ap.add_argument("--baselines", default="nearest_neighbour,progressive_transformers")
    ap.add_argument("--pt-steps", type=int, default=400)
    ap.add_argument("--fgd-steps", type=int, default=600)
    ap.add_argument("--p2t-steps", type=int, default=300,
                    help="training steps of the pose -> text back-translation model")
    ap.add_argument("--no-raw", action="store_true",
                    help="skip the `ours_raw` row (ours without the kinematic clean-up)")
    ap.add_argument("--raw-ablations", action="store_true",
                    help="score the ablation checkpoints without the clean-up (rows "
                         "ablation_NAME_raw) instead of with it")
    ap.add_argument("--no-checks", action="store_true",
                    help="skip HSIC / channel swap of the ablation checkpoints (faster)")
    ap.add_argument("--reference", default=None,
                    help="method the paired t-tests compare against (default ours, else "
                         "ablation_full)")
    ap.add_argument("--cache-dir", default="out/eval_cache")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="out/eval.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    started = time.perf_counter()

    sources = tuple(x.strip() for x in args.sources.split(",") if x.strip())
    corpus = data.load_corpus(args.shared, sources=sources,
                              data_roots=_pairs(args.data_root, "--data-root"))
    keep = (lambda s: True) if args.include_2d else (lambda s: not s.meta.get("is_2d"))
    train = [s for s in corpus["train"] if keep(s)]
    test = [s for s in corpus[args.split] if keep(s)][: args.max_sequences]
    if not train or not test:
        raise SystemExit(f"nothing to evaluate: {len(train)} train, {len(test)} {args.split}")
    cache = Path(args.cache_dir)
    print(f"corpus: {len(train)} train, {len(test)} {args.split} sequences", file=sys.stderr)
    fgd = FGD.cached(train, cache / "fgd_ae.pt", steps=args.fgd_steps)
    t0 = time.perf_counter()
    p2t = PoseToText.cached(train, cache, steps=args.p2t_steps)
    p2t_path = PoseToText.cache_path(train, cache, args.p2t_steps)
    print(f"  pose -> text model ready in {time.perf_counter() - t0:.0f} s ({p2t_path})",
          file=sys.stderr)
    bt = BackTranslation(p2t, RetrievalBackTranslator(train))
    sentences = len({s.text for s in train if s.text})

    methods: dict[str, dict] = {}
    gt = score_outputs(test, test, fgd, bt)
    # control: each test sentence scored against the next test sentence's real poses; if this
    # is as high as the ground truth's, back-translation does not read the signing's content
    langs = [t.meta.get("language", "auto") for t in test]
    shuffled_control = p2t.score(test[1:] + test[:1], [t.text for t in test], langs)
    methods["ground_truth"] = gt
    wanted = [b.strip() for b in args.baselines.split(",") if b.strip()]
    if "nearest_neighbour" in wanted:
        methods["nearest_neighbour"] = evaluate_generator("nearest_neighbour",
                                                          RetrievalBaseline(train), test, fgd, bt)
    if "progressive_transformers" in wanted:
        pt_path = cache / f"pt_baseline_{fingerprint(train)}_{args.pt_steps}.pt"
        if pt_path.exists():
            pt = ProgressiveTransformerBaseline.load(pt_path)
        else:
            t0 = time.perf_counter()
            pt = ProgressiveTransformerBaseline.train(train, steps=args.pt_steps)
            pt.save(pt_path)
            print(f"  trained PT baseline in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        methods["progressive_transformers"] = evaluate_generator("progressive_transformers", pt,
                                                                 test, fgd, bt)
    if args.checkpoint:
        methods["ours"] = evaluate_checkpoint("ours", Path(args.checkpoint), args.backend, test,
                                              fgd, bt)
        if not args.no_raw:
            methods["ours_raw"] = evaluate_checkpoint("ours_raw", Path(args.checkpoint),
                                                      args.backend, test, fgd, bt, raw=True,
                                                      checks=False)
    ablation_paths = _pairs(args.ablation_checkpoints, "--ablation-checkpoints")
    names = list(ABLATIONS) if args.ablations else []
    names += [n for n in ablation_paths if n not in names]  # e.g. full=... (same schedule)
    if names:
        for name in names:
            path = Path(ablation_paths.get(name, f"runs/ablations/{name}.pt"))
            label = f"ablation_{name}" + ("_raw" if args.raw_ablations else "")
            row = evaluate_checkpoint(label, path, args.backend, test, fgd, bt,
                                      raw=args.raw_ablations, checks=not args.no_checks)
            if "missing checkpoint" in row.get("status", "") and name in ABLATIONS:
                row["status"] += (f" (train: scripts/train.py --preset bundled "
                                  f"--{name.replace('_', '-')} --out {path})")
            methods[label] = row

    print_table(methods)
    candidates = ([args.reference] if args.reference
                  else ["ours", "ablation_full", "ablation_full_raw"])
    reference = next((n for n in candidates if "per_sequence" in methods.get(n, {})), None)
    stats = data.describe(corpus)
    payload = {
        "methods": methods,
        "metrics": list(METRICS),
        "paired_t_tests": {"reference": reference,
                           "p_values": paired_tests(methods, reference) if reference else {}},
        "meta": {
            "split": args.split, "test_sequences": len(test), "train_sequences": len(train),
            "corpus": stats, "include_2d": args.include_2d,
            "fgd": {"window": 32, "stride": 8, "feature_dim": 16,
                    "cache": str(cache / "fgd_ae.pt")},
            "back_translation": {
                "model": "GRU pose encoder + attention word decoder, greedy "
                         f"(model/eval/pose_to_text.py), {args.p2t_steps} steps",
                "retrieval": "nearest training sentence by DTW (keys *_retrieval)",
                "train_sequences": len(train), "train_sentences": sentences,
                "vocabulary_words": len(p2t.vocab) - 4, "cache": str(p2t_path),
                "shuffled_control": shuffled_control,
                "note": f"both rest on {sentences} training sentences: they can only say "
                        "training words, so on unseen test sentences this is a weak signal"},
            "torch_threads": args.threads, "wall_s": round(time.perf_counter() - started, 1),
        },
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2, ensure_ascii=False, default=float),
                   encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
