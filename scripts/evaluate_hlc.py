"""Reconstruction error of the HLC tokenizer on held-out clips of every kind.

    .venv/bin/python scripts/evaluate_hlc.py [NAME=CHECKPOINT ...] [--out out/eval_hlc.json]

Default checkpoint: ours=model/assets/bundled.pt. Held-out clips: the test split's 3-D
sentences (model.data.load_corpus), and every 10th fingerspelled letter and lexicon sign
(model.pose_clips, never trained on by scripts/train.py). Prints one table row per
checkpoint and kind: joint error (shoulder widths) and finger-angle error per hand (degrees);
the JSON also has the error per finger joint. First row: the baseline that knows no clip, the
mean training pose (3-D sentences + training clips) held still.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import torch  # noqa: E402

from signgen.model.checkpoint import load_checkpoint, model_from_payload  # noqa: E402
from signgen.model.data import load_corpus  # noqa: E402
from signgen.model.eval.reconstruction import mean_pose, summarise  # noqa: E402
from signgen.model.pose_clips import load_pose_clips  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("checkpoints", nargs="*", default=["ours=model/assets/bundled.pt"],
                    metavar="NAME=PATH")
    ap.add_argument("--shared", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="out/eval_hlc.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    corpus = load_corpus(args.shared)
    clips = load_pose_clips(args.shared)
    kinds = {"sentences (test)": [s for s in corpus["test"] if not s.meta.get("is_2d")]}
    for name in ("fingerspelling", "lexicon_sgg"):
        kinds[f"{name} (held out)"] = [s for s in clips.heldout if s.meta.get("dataset") == name]
    kinds["all held out"] = [s for group in list(kinds.values()) for s in group]
    result: dict = {"kinds": {k: len(v) for k, v in kinds.items()}, "checkpoints": {}}
    print("| checkpoint | held-out clips | n | joint error (sw) | left fingers (deg) "
          "| right fingers (deg) |")
    print("|---|---|---|---|---|---|")
    baseline = mean_pose([s for s in corpus["train"] if not s.meta.get("is_2d")] + clips.train)
    for item in ["training mean pose (held still)="] + list(args.checkpoints):
        name, _, path = item.partition("=")
        model = (model_from_payload(load_checkpoint(Path(path)), Path(path)).eval() if path
                 else baseline)
        rows = {}
        for kind, seqs in kinds.items():
            rows[kind] = summarise(model, seqs)
            r = rows[kind]
            print(f"| {name} | {kind} | {r['clips']} | {r['joint_error']:.3f} | "
                  f"{r['left_finger_deg']:.1f} | {r['right_finger_deg']:.1f} |")
        result["checkpoints"][name] = {"path": str(path), "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2), encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
