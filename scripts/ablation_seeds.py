"""Summarise ablations trained over several seeds from one scripts/evaluate.py JSON.

    .venv/bin/python scripts/ablation_seeds.py out/eval_seeds.json [--reference full]
        [--metrics kvr,bone_dev_pct,angle_viol_pct,ras,ras_self]

Rows named ablation_<variant>_s<seed>[_raw] (e.g. --ablation-checkpoints full_s0=PATH
no_kals_s0=PATH ...) are grouped by variant. For each variant and metric: the mean over the
test sequences per seed, their mean and standard deviation over seeds, and two paired t-tests
against the reference variant: over the test sequences (each sequence's value averaged over
the seeds; n = test sequences) and over the seeds (each seed's mean; n = seeds, needs the same
seeds in both). Prints a Markdown table and writes <input>_seeds.json next to the input.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
from scipy import stats

ROW = re.compile(r"^ablation_(?P<variant>.+)_s(?P<seed>\d+)(?P<raw>_raw)?$")


def group(methods: dict) -> dict[str, dict[int, dict]]:
    out: dict[str, dict[int, dict]] = {}
    for name, row in methods.items():
        m = ROW.match(name)
        if m and "per_sequence" in row:
            out.setdefault(m["variant"], {})[int(m["seed"])] = row["per_sequence"]
    return out


def _ttest(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 2 or np.allclose(a - b, 0.0):
        return 1.0
    return float(stats.ttest_rel(a, b).pvalue)


def summarise(groups: dict[str, dict[int, dict]], reference: str, metrics: list[str]) -> dict:
    if reference not in groups:
        raise SystemExit(f"no rows for the reference variant {reference!r}; have {sorted(groups)}")
    out: dict = {}
    ref = groups[reference]
    for variant, seeds in groups.items():
        row: dict = {"seeds": sorted(seeds)}
        for key in metrics:
            per_seed = {s: np.asarray(v[key], float) for s, v in seeds.items() if key in v}
            if not per_seed:
                continue
            means = np.array([per_seed[s].mean() for s in sorted(per_seed)])
            entry = {"mean": float(means.mean()), "sd_over_seeds": float(means.std(ddof=1))
                     if means.size > 1 else 0.0, "per_seed": [float(x) for x in means]}
            if variant != reference:
                ref_seq = np.mean([np.asarray(ref[s][key], float) for s in ref], axis=0)
                var_seq = np.mean(list(per_seed.values()), axis=0)
                entry["p_sequences"] = _ttest(ref_seq, var_seq)
                common = sorted(set(ref) & set(per_seed))
                entry["p_seeds"] = _ttest(np.array([np.mean(ref[s][key]) for s in common]),
                                          np.array([per_seed[s].mean() for s in common]))
            row[key] = entry
        out[variant] = row
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("eval_json")
    ap.add_argument("--reference", default="full")
    ap.add_argument("--metrics", default="kvr,bone_dev_pct,angle_viol_pct,ras,ras_self,dtw_mje")
    args = ap.parse_args(argv)
    path = Path(args.eval_json)
    methods = json.loads(path.read_text(encoding="utf-8"))["methods"]
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    summary = summarise(group(methods), args.reference, metrics)
    print("| variant | seeds | " + " | ".join(metrics) + " |")
    print("|---|---|" + "---|" * len(metrics))
    for variant, row in summary.items():
        cells = []
        for key in metrics:
            e = row.get(key)
            if not e:
                cells.append("-")
                continue
            cell = f"{e['mean']:.3f} ± {e['sd_over_seeds']:.3f}"
            if "p_sequences" in e:
                cell += f" (p={e['p_sequences']:.3g} / {e['p_seeds']:.3g})"
            cells.append(cell)
        print(f"| {variant} | {len(row['seeds'])} | " + " | ".join(cells) + " |")
    out = path.with_name(path.stem + "_seeds.json")
    out.write_text(json.dumps({"reference": args.reference, "variants": summary}, indent=2),
                   encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
