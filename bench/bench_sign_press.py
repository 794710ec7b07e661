"""What an animator waits for after pressing Sign: the real operator route, cold and warm.

    .venv/bin/python bench/bench_sign_press.py [--rigs default,mpfb] [--presses 5]
        [--batch-items 4] [--baseline-root /tmp/speed-base]

For each rig (the default character, /work/shared/rigs/mpfb_game_engine.glb) a FRESH process:
  * imports bpy and puts the rig in the scene (not timed: Blender's own start and the user's
    file; reported as `scene_s`),
  * cold  = import the add-on package + register + the first `bpy.ops.signgen.sign()` on a
            10 s sentence (model load, lexicons, everything the first press pays),
  * warm  = the median of the later presses (same sentence, new takes each time),
  * stages_ms = the median warm press split by stage (the project's functions, timed by
            wrapping them here: nothing in the add-on changes for the bench),
  * baseline (same process, same presses): the rig-layer KALS check stepping the depsgraph
            every frame (`kals_layers.RIG_EVALUATION = "depsgraph"`, the route before the FK
            check) -> `warm_depsgraph_s` and `ratio_warm_vs_depsgraph`.
Then the batch on the default character (scripts/signgen_batch.py, several --text items,
no rendering, no .blend written): `batch_first_item_s` (set-up + first item),
`batch_next_item_s` (median of the later items).
`--baseline-root DIR`: the same measurements with the add-on loaded from another checkout
(e.g. `git clone /work/wt-speed /tmp/speed-base && git -C /tmp/speed-base checkout a428b64`)
for before/after ratios.
The last line is one JSON object (the default character's figures at top level, every rig
under `rigs`).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
MPFB = HERE.parent / "shared" / "rigs" / "mpfb_game_engine.glb"
# bench_generator's sentence (a PHOENIX training sentence) through the planner: about 10 s
SENTENCE = ("im nordwesten bleibt es heute nacht meist trocken sonst muss mit teilweise "
            "kräftigen schauern gerechnet werden örtlich mit blitz und donner .")
SPEED = 1.0
BATCH_TEXTS = ("im nordwesten bleibt es heute nacht meist trocken",
               "morgen scheint im süden die sonne",
               "am wochenende wird es kälter mit regen",
               "und nun die wettervorhersage für morgen",
               "im osten gibt es gewitter")

# (module under the package, attribute, stage name): top-level stages of one press; stages
# with a '/' are nested inside another and not added to the sum.
STAGES = (
    ("app.keypoints", "generate_keypoints", "generate"),
    ("model.inference", "Generator.generate", "generate/network+cleanup"),
    ("app.take", "match_rig", "match_rig"),
    ("rigs.solver", "retarget", "retarget"),
    ("app.blender.bake", "bake_result", "bake"),
    ("app.take", "run_kals", "kals_source"),
    ("app.blender.kals_layers", "rig_check", "kals_rig"),
    ("app.take", "violation_rows", "violation_rows"),
    ("app.blender.highlight", "apply_highlights", "highlight"),
    ("operators.common", "show_take", "show_take"),
    ("app.blender.preview", "remove_preview", "remove_preview"),
    ("app.keypoints", "store_sequence", "store_sequence"),
)


# ------------------------------------------------------------------ child: one fresh process

def _wrap_stages(package: str, times: dict[str, float]) -> None:
    import importlib
    for module_name, attr, stage in STAGES:
        try:
            module = importlib.import_module(f"{package}.{module_name}")
        except ImportError:
            continue
        owner, name = module, attr
        if "." in attr:
            cls_name, name = attr.split(".")
            owner = getattr(module, cls_name, None)
            if owner is None:
                continue
        original = getattr(owner, name, None)
        if original is None:
            continue

        def timed(*args, __f=original, __s=stage, **kwargs):
            t0 = time.perf_counter()
            try:
                return __f(*args, **kwargs)
            finally:
                times[__s] = times.get(__s, 0.0) + time.perf_counter() - t0
        setattr(owner, name, timed)
        # Modules that imported the function by name (`from .x import f`) hold their own
        # reference: point those at the timed one too.
        for mod_name, mod in list(sys.modules.items()):
            if mod is not None and mod_name.startswith(f"{package}.") and \
                    getattr(mod, name, None) is original:
                setattr(mod, name, timed)


def child(args: argparse.Namespace) -> int:
    root = Path(args.root).resolve()
    t_scene = time.perf_counter()
    import bpy
    sys.path.insert(0, str(root))
    rig = _load_scene(bpy, args.rig, root)
    scene_s = time.perf_counter() - t_scene

    t0, c_cold = time.perf_counter(), time.process_time()
    import signgen_bootstrap
    package = signgen_bootstrap.load_package()
    if not hasattr(bpy.types.Scene, "signgen"):
        package.register()
    settings = bpy.context.scene.signgen
    settings.text = SENTENCE
    settings.speed = SPEED
    settings.target_rig = rig
    register_s = time.perf_counter() - t0
    if bpy.ops.signgen.sign() != {'FINISHED'}:
        raise SystemExit("the first Sign press did not finish")
    cold_s = time.perf_counter() - t0
    cold_cpu_s = time.process_time() - c_cold

    kals_layers = sys.modules.get("signgen.app.blender.kals_layers")
    modes = ["default"] + (["depsgraph"] if hasattr(kals_layers, "RIG_EVALUATION") else [])
    out: dict = {"rig": args.rig, "rig_object": rig.name, "scene_s": round(scene_s, 3),
                 "register_s": round(register_s, 3), "cold_s": round(cold_s, 3),
                 "cold_cpu_s": round(cold_cpu_s, 3),
                 "frames": int(bpy.context.scene.frame_end - bpy.context.scene.frame_start + 1),
                 "scene_fps": bpy.context.scene.render.fps / bpy.context.scene.render.fps_base}
    times: dict[str, float] = {}
    _wrap_stages("signgen", times)
    for mode in modes:
        if mode == "depsgraph":
            kals_layers.RIG_EVALUATION = "depsgraph"
        presses, cpu, stage_runs = [], [], []
        for _ in range(args.presses):
            times.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            if bpy.ops.signgen.sign() != {'FINISHED'}:
                raise SystemExit(f"a warm Sign press ({mode}) did not finish")
            presses.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            stage_runs.append(dict(times))
        median = statistics.median(presses)
        key = "warm_s" if mode == "default" else "warm_depsgraph_s"
        out[key] = round(median, 4)
        out[key.replace("_s", "_all_s")] = [round(p, 4) for p in presses]
        # CPU seconds of this process (all its threads): what the press costs without the
        # other processes on a shared machine (wall >= cpu / threads)
        out[key.replace("_s", "_cpu_s")] = round(statistics.median(cpu), 4)
        if mode == "default":
            stages = {s: round(1000 * statistics.median(r.get(s, 0.0) for r in stage_runs), 2)
                      for s in sorted({k for r in stage_runs for k in r})}
            others = [p - sum(v for k, v in r.items() if "/" not in k)
                      for p, r in zip(presses, stage_runs)]
            stages["other"] = round(1000 * statistics.median(others), 2)
            out["stages_ms"] = stages
        else:
            out["kals_rig_depsgraph_ms"] = round(1000 * statistics.median(
                r.get("kals_rig", 0.0) for r in stage_runs), 2)
    seq_frames = bpy.context.scene.get("signgen_keypoints", {}).get("frames", 0)
    fps = bpy.context.scene.get("signgen_keypoints", {}).get("fps", 25.0)
    out["animation_s"] = round(float(seq_frames) / float(fps), 3) if seq_frames else None
    print(json.dumps(out), flush=True)
    return 0


def _load_scene(bpy, rig: str, root: Path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if rig == "default":
        # The character is part of the user's scene here, not of the press.
        import signgen_bootstrap
        signgen_bootstrap.load_package()
        try:
            from signgen.app.blender.character_cache import add_default_character
        except ImportError:  # a checkout from before the cache
            from signgen.app.blender.default_character import build_default_character \
                as add_default_character
        obj = add_default_character(bpy.context)
        for name in [m for m in sys.modules if m == "signgen" or m.startswith("signgen.")]:
            del sys.modules[name]  # the cold press imports the add-on afresh
        return obj
    path = MPFB if rig == "mpfb" else Path(rig)
    bpy.ops.import_scene.gltf(filepath=str(path))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    return max(arms, key=lambda o: len(o.data.bones))


# ------------------------------------------------------------------ parent

def _env() -> dict:
    """Both checkouts read the same lexicons (the default looks next to the checkout)."""
    env = dict(os.environ)
    data = HERE.parent / "shared" / "data"
    env.setdefault("SIGNGEN_LEXICON_DIRS", os.pathsep.join(
        str(d) for d in (data / "fingerspelling", data / "lexicon_sgg") if d.is_dir()))
    return env


def run_child(root: Path, rig: str, presses: int) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--rig", rig,
           "--root", str(root), "--presses", str(presses)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env())
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stdout[-3000:] + proc.stderr[-3000:])
        raise SystemExit(f"bench child failed for {rig} ({root})")
    return json.loads(lines[-1])


def run_batch(root: Path, items: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as out:
        cmd = [sys.executable, str(root / "scripts" / "signgen_batch.py"), "--out", out,
               "--no-blend"]
        for text in BATCH_TEXTS[:items]:
            cmd += ["--text", text]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_env())
        wall = time.perf_counter() - t0
        summary_path = Path(out) / "summary.json"
        if not summary_path.is_file():
            sys.stderr.write(proc.stdout[-3000:] + proc.stderr[-3000:])
            raise SystemExit(f"batch run failed ({root})")
        summary = json.loads(summary_path.read_text())
    seconds = [i.get("seconds", float("nan")) for i in summary["items"]]
    return {"batch_setup_s": summary.get("setup_s"),
            "batch_first_item_s": round(summary.get("setup_s", 0.0) + seconds[0], 3),
            "batch_next_item_s": round(statistics.median(seconds[1:]), 3) if len(seconds) > 1
            else None,
            "batch_items_s": seconds, "batch_ok": summary.get("ok"),
            "batch_process_wall_s": round(wall, 2)}


def measure(root: Path, rigs: list[str], presses: int, batch_items: int) -> dict:
    per_rig = {rig: run_child(root, rig, presses) for rig in rigs}
    head = per_rig.get("default") or next(iter(per_rig.values()))
    out = {k: head.get(k) for k in ("cold_s", "warm_s", "animation_s", "stages_ms", "rig")}
    if head.get("animation_s") and head.get("warm_s"):
        out["warm_realtime_factor"] = round(head["animation_s"] / head["warm_s"], 1)
    for rig, r in per_rig.items():
        if r.get("animation_s") and r.get("warm_s"):
            r["warm_realtime_factor"] = round(r["animation_s"] / r["warm_s"], 1)
        if r.get("warm_depsgraph_s"):
            r["ratio_warm_vs_depsgraph"] = round(r["warm_depsgraph_s"] / r["warm_s"], 2)
    out["rigs"] = per_rig
    if batch_items > 0:
        out.update(run_batch(root, batch_items))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rigs", default="default,mpfb")
    ap.add_argument("--presses", type=int, default=5)
    ap.add_argument("--batch-items", type=int, default=4)
    ap.add_argument("--baseline-root", default="", help="another checkout to compare against")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--rig", default="default", help=argparse.SUPPRESS)
    ap.add_argument("--root", default=str(HERE), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    rigs = [r.strip() for r in args.rigs.split(",") if r.strip()]
    load = os.getloadavg()
    result = measure(HERE, rigs, args.presses, args.batch_items)
    result["loadavg_1m_before"] = round(load[0], 2)
    if args.baseline_root:
        base = measure(Path(args.baseline_root).resolve(), rigs, args.presses, args.batch_items)
        result["baseline"] = {"root": args.baseline_root, **base}
        for key in ("cold_s", "warm_s", "batch_first_item_s", "batch_next_item_s"):
            if base.get(key) and result.get(key):
                result[f"ratio_{key}_baseline_vs_now"] = round(base[key] / result[key], 2)
        for rig in rigs:
            b, n = base["rigs"][rig], result["rigs"][rig]
            n["ratio_warm_baseline_vs_now"] = round(b["warm_s"] / n["warm_s"], 2)
            n["ratio_cold_baseline_vs_now"] = round(b["cold_s"] / n["cold_s"], 2)
    result["cpu_count"] = os.cpu_count()
    result["loadavg_1m_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
