"""Latency and throughput of the bundled generator: onnxruntime vs the torch reference.

    .venv/bin/python bench/bench_generator.py [--checkpoint model/assets/bundled.pt]
        [--repeat 7] [--threads 2]

latency  = median wall time from text to the first frame being available (the generator is
           one-shot: the whole phrase is decoded at once, so this is the full phrase time)
throughput = frames generated per second of wall time (a ~10 s sentence, ~250 frames)
peak_mb  = peak resident memory of this process after the onnx runs (load + generate),
           then after loading and running torch as well (baseline_peak_mb).
The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

from signgen.model.inference import BUNDLED, Generator  # noqa: E402

# a PHOENIX training sentence (7.4 s in the data), generated at speed 0.75: ~10 s of motion
SENTENCE = ("im nordwesten bleibt es heute nacht meist trocken sonst muss mit teilweise "
            "kräftigen schauern gerechnet werden örtlich mit blitz und donner .")
SPEED = 0.75


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(gen: Generator, repeat: int) -> dict:
    gen.generate(SENTENCE, seed=0, speed=SPEED)  # warm-up (session / allocator)
    times, raw_times, frames = [], [], 0
    for k in range(repeat):
        t0 = time.perf_counter()
        seq = gen.generate(SENTENCE, seed=k, speed=SPEED)
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        gen.generate(SENTENCE, seed=k, speed=SPEED, cleanup=False)
        raw_times.append(time.perf_counter() - t0)
        frames = seq.num_frames
    med = statistics.median(times)
    return {"latency_ms": round(med * 1000, 2), "frames": frames,
            "frames_per_s": round(frames / med, 1), "seconds_of_motion": frames / 25.0,
            "network_ms": round(statistics.median(raw_times) * 1000, 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--checkpoint", default=str(BUNDLED))
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    onnx = Generator.load(args.checkpoint, backend="onnx")
    onnx_load = time.perf_counter() - t0
    ours = measure(onnx, args.repeat)
    peak_onnx = _peak_mb()
    torch_imported_before = "torch" in sys.modules
    import torch
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    ref = Generator.load(args.checkpoint, backend="torch")
    torch_load = time.perf_counter() - t0
    base = measure(ref, args.repeat)
    print(f"onnxruntime: {ours['latency_ms']} ms for {ours['frames']} frames "
          f"({ours['frames_per_s']} frames/s; {ours['network_ms']} ms without the kinematic "
          f"clean-up), load {onnx_load:.2f} s")
    print(f"torch      : {base['latency_ms']} ms for {base['frames']} frames "
          f"({base['frames_per_s']} frames/s; {base['network_ms']} ms without the kinematic "
          f"clean-up), load {torch_load:.2f} s")
    print(f"speed-up onnx vs torch: {base['latency_ms'] / max(ours['latency_ms'], 1e-9):.2f}x")
    print(json.dumps({
        "bench": "generator", "sentence_frames": ours["frames"],
        "latency_ms": ours["latency_ms"], "frames_per_s": ours["frames_per_s"],
        "peak_mb": round(peak_onnx, 1), "network_ms": ours["network_ms"],
        "baseline_network_ms": base["network_ms"], "torch_loaded_during_onnx_runs": torch_imported_before,
        "baseline": "torch backend (same checkpoint, same process)",
        "baseline_latency_ms": base["latency_ms"], "baseline_frames_per_s": base["frames_per_s"],
        "baseline_peak_mb": round(_peak_mb(), 1),
        "speedup": round(base["latency_ms"] / max(ours["latency_ms"], 1e-9), 2),
        "threads": args.threads, "repeat": args.repeat}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
