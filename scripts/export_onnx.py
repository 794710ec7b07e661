"""Export a generator checkpoint to ONNX for torch-free inference.

    .venv/bin/python scripts/export_onnx.py [--checkpoint model/assets/bundled.pt] [--out PATH]

Default output: the checkpoint's path with suffix .onnx (model/assets/bundled.onnx).
Prints the max |onnxruntime - torch| difference on a few sentences.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import numpy as np  # noqa: E402

from signgen.model.inference import BUNDLED, Generator  # noqa: E402
from signgen.model.onnx_export import export_onnx  # noqa: E402

SENTENCES = ("und nun die wettervorhersage für morgen.", "regen und schnee.",
             "im nordwesten bleibt es heute nacht meist trocken.")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--checkpoint", default=str(BUNDLED))
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out = export_onnx(args.checkpoint, args.out)
    ort = Generator.load(out, backend="onnx")
    ref = Generator.load(args.checkpoint, backend="torch")
    diff = 0.0
    for text in SENTENCES:
        a, b = ort.generate(text, seed=1), ref.generate(text, seed=1)
        diff = max(diff, float(np.abs(a.joints - b.joints).max()))
    print(json.dumps({"onnx": str(out), "size_mb": round(out.stat().st_size / 2 ** 20, 2),
                      "max_abs_diff": diff}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
