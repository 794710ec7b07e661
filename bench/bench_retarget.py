"""Retarget + bake one real keypoint sequence onto a real rig two ways, and compare them.

    .venv/bin/python bench/bench_retarget.py [--rig FILE.glb|FILE.blend] [--keypoints FILE]
                                             [--index N] [--repeat K] [--ours-root DIR]

ours:    what a Sign / Retarget press runs before its KALS check, through the add-on's own
         functions: app.take.match_rig (read the armature, load the presets, detect the
         preset), app.take.retarget_options (the rig's nose from its mesh), rigs.solver.retarget,
         app.blender.bake.bake_result
blender: bench/blender_route.py (keypoints fitted to the rig's proportions, keyed empties, IK +
         pole on the arms, Damped Track on clavicles, hands and fingers (to far aim targets),
         bpy.ops.nla.bake with visual keying, the helper empties removed)
Both are timed from keypoints in memory to a baked action on a fresh copy of the rig (rig and
keypoint loading not timed), and both are measured the same way, after the timing, on the
depsgraph-evaluated baked rig:
  * sign fidelity (rigs.fidelity, targets from the keypoints and the rig's measured
    proportions, tracked frames only): {ours,blender}_wrist_err_sw_median/_p95 (shoulder
    widths), _handshape_deg_median/_p95, _thumb_deg_median, _palm_deg_median (degrees),
    {ours,blender}_contact_f1, _missing_jump_max_deg, _wrist_new_violations /
    _wrist_new_excess_max_deg (wrist angle-frames past the KALS limit where the source's is
    within it, and by how much); untracked_share (the source's);
  * direction error: per-bone direction (degrees) against the keypoint segments, over every
    mapped arm/hand/finger bone and frame ({ours,blender}_median_deg / _p95_deg). The Blender
    route copies directions, so this is its own criterion, not where the hands land.
Speed: `ratio` = best of --repeat (the routes interleaved), `ratio_first` = the first run of
each (a rig SignGen has not seen in this process: no cache can help it).
--ours-root DIR: "ours" loaded from another checkout (package `signgen_ours`), e.g. the code
before a change, timed against the same Blender route in the same run.
Default: PHOENIX14T dev sequence 1 on Blender's generated Rigify human. --keypoints also
takes a MediaPipe landmark JSON (asl_signs_mediapipe). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import blender_route as route  # noqa: E402
from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.app.blender.rig_measures import mesh_nose  # noqa: E402
from signgen.rigs import fidelity  # noqa: E402
from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.rigs.rig_model import RigError  # noqa: E402

DEFAULT_KEYPOINTS = signgen_bootstrap.SHARED / "data" / "phoenix14t_pt50" / "dev.skels"
RIGIFY = "blender-rigify-human"


def load_rig(spec: str) -> bpy.types.Object:
    """A fresh scene holding the rig (app.blender.rig_files.load_rig_scene); bad specs end the run."""
    try:
        return load_rig_scene(spec)
    except RigError as exc:
        raise SystemExit(f"--rig: {exc}") from exc


def stats(errors: np.ndarray) -> tuple[float, float]:
    valid = errors[np.isfinite(errors)]
    return float(np.median(valid)), float(np.percentile(valid, 95))


STAGES: dict[str, list[float]] = {"match_rig": [], "rig_nose": [], "retarget": [], "bake": []}


def ours_package(root: str | None):
    """The package "ours" runs from: this checkout's `signgen`, or (`--ours-root`) another
    checkout's, imported as `signgen_ours` through that checkout's own bootstrap."""
    if not root:
        return sys.modules["signgen"]
    import importlib.util
    path = Path(root).resolve() / "signgen_bootstrap.py"
    if not path.is_file():
        raise SystemExit(f"--ours-root: no signgen_bootstrap.py in {root}")
    spec = importlib.util.spec_from_file_location("signgen_bootstrap_ours", path)
    boot = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(boot)
    return boot.load_package("signgen_ours")


def ours_functions(package) -> tuple:
    """(match_rig, retarget_options, retarget, bake_result, KeypointSequence) of `package`:
    the press's route, and the sequence type its solver takes."""
    import importlib
    take = importlib.import_module(f"{package.__name__}.app.take")
    solver = importlib.import_module(f"{package.__name__}.rigs.solver")
    bake = importlib.import_module(f"{package.__name__}.app.blender.bake")
    sequence = importlib.import_module(f"{package.__name__}.core.sequence")
    return (take.match_rig, take.retarget_options, solver.retarget, bake.bake_result,
            sequence.KeypointSequence)


def set_scene_fps(fps: float) -> None:
    """The scene runs at the sequence's own rate (29.97 = 30 / 1.001), so both routes key one
    frame per keypoint frame and the measurement reads them back frame for frame."""
    render = bpy.context.scene.render
    render.fps = max(1, int(round(fps)))
    render.fps_base = render.fps / float(fps)


# scripts/measure_retarget_accuracy.py: its key loader
MEASURE = signgen_bootstrap.load_script("measure_retarget_accuracy.py", "measure_retarget_accuracy")
FIDELITY: dict[str, dict] = {}


def measure_fidelity(obj: bpy.types.Object, bone_map: dict, seq) -> dict:
    """rigs.fidelity on the evaluated baked rig (every mapped bone, frame by frame)."""
    rig = rig_from_armature(obj)
    bones = sorted(set(bone_map.values()))
    posed = route.evaluated_matrices(obj, bones, seq.num_frames)
    return fidelity.fidelity_report(seq.joints, seq.mask, posed, rig, bone_map,
                                    mesh_nose(obj, bone_map))


def run_ours(rig_spec: str, seq, functions: tuple
             ) -> tuple[tuple[float, float], np.ndarray, list[str], dict]:
    match_rig, retarget_options, retarget, bake_result, sequence_type = functions
    # the same keypoints as the package's own type (built before the timing)
    keypoints = seq if isinstance(seq, sequence_type) else sequence_type(
        joints=seq.joints, confidence=seq.confidence, fps=seq.fps, text=seq.text,
        gloss=seq.gloss, meta=dict(seq.meta))
    obj = load_rig(rig_spec)
    set_scene_fps(seq.fps)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        match = match_rig(obj)
    except Exception as exc:  # noqa: BLE001 - app.errors.SignGenError of either checkout
        raise SystemExit(f"no preset fits the rig: {exc}") from exc
    t1 = time.perf_counter()
    options = retarget_options(obj, match)
    t2 = time.perf_counter()
    result = retarget(keypoints, match.rig, match.bone_map, options=options,
                      bone_properties=match.bone_properties)
    t3 = time.perf_counter()
    bake_result(obj, result, action_name="bench ours", scene_fps=float(seq.fps))
    t4 = time.perf_counter()
    elapsed = (t4 - t0, time.process_time() - c0)
    for stage, dt in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
        STAGES[stage].append(dt)
    bone_map = dict(match.bone_map)
    errors, roles = route.direction_errors(obj, bone_map, seq)
    if "ours" not in FIDELITY:
        FIDELITY["ours"] = measure_fidelity(obj, bone_map, seq)
    return elapsed, errors, roles, bone_map


def run_blender(rig_spec: str, seq, bone_map: dict
                ) -> tuple[tuple[float, float], np.ndarray, list[str]]:
    obj = load_rig(rig_spec)
    set_scene_fps(seq.fps)
    t0, c0 = time.perf_counter(), time.process_time()
    route.blender_route(seq, obj, bone_map)
    elapsed = (time.perf_counter() - t0, time.process_time() - c0)
    errors, roles = route.direction_errors(obj, bone_map, seq)
    if "blender" not in FIDELITY:
        FIDELITY["blender"] = measure_fidelity(obj, bone_map, seq)
    return elapsed, errors, roles


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rig", default=RIGIFY,
                        help=f"rig file (.glb/.gltf/.fbx/.blend) or {RIGIFY!r} (default)")
    parser.add_argument("--keypoints", default=str(DEFAULT_KEYPOINTS),
                        help="keypoint file (default: PHOENIX14T dev.skels)")
    parser.add_argument("--index", type=int, default=1, help="sequence number in the file")
    parser.add_argument("--repeat", type=int, default=3,
                        help="timed runs per route (the best is reported)")
    parser.add_argument("--ours-root", default="",
                        help="run 'ours' from another checkout (e.g. the code before a change)")
    args = parser.parse_args(argv)
    functions = ours_functions(ours_package(args.ours_root))

    sequences = MEASURE.load_sequences(Path(args.keypoints))
    if not 0 <= args.index < len(sequences):
        raise SystemExit(f"{args.keypoints}: has {len(sequences)} sequences, no --index "
                         f"{args.index}")
    seq = sequences[args.index]
    frames = seq.num_frames
    name = f"{Path(args.keypoints).name}#{args.index} ({frames} frames)"
    print(f"sequence {name}: {seq.text!r}")
    print(f"rig {args.rig}")

    # Interleaved, so both routes see the same load on a shared machine; best of each.
    ours_times, blender_times = [], []
    for _ in range(max(1, args.repeat)):
        t, ours_err, ours_roles, bone_map = run_ours(args.rig, seq, functions)
        ours_times.append(t)
        t, blender_err, blender_roles = run_blender(args.rig, seq, bone_map)
        blender_times.append(t)
    ours_wall, ours_cpu = (min(x) for x in zip(*ours_times))
    blender_wall, blender_cpu = (min(x) for x in zip(*blender_times))
    ours_fps, blender_fps = frames / ours_wall, frames / blender_wall
    ratio_first = blender_times[0][0] / ours_times[0][0]
    om, op = stats(ours_err)
    bm, bp = stats(blender_err)
    print(f"ours    : {ours_fps:9.1f} frames/s  ({ours_wall * 1000:.1f} ms wall, "
          f"{ours_cpu * 1000:.1f} ms CPU), direction error median {om:.2f} deg, "
          f"p95 {op:.2f} deg over {len(ours_roles)} bones")
    print(f"blender : {blender_fps:9.1f} frames/s  ({blender_wall * 1000:.1f} ms wall, "
          f"{blender_cpu * 1000:.1f} ms CPU), direction error median {bm:.2f} deg, "
          f"p95 {bp:.2f} deg over {len(blender_roles)} bones")
    print(f"ratio (ours / blender frames per second): {ours_fps / blender_fps:.1f}x wall, "
          f"{blender_cpu / ours_cpu:.1f}x CPU time; first runs {ratio_first:.1f}x wall "
          f"({ours_times[0][0] * 1000:.1f} / {blender_times[0][0] * 1000:.1f} ms)")
    stage_ms = {k: round(min(v) * 1000, 1) for k, v in STAGES.items()}
    print("ours, best time per stage (ms): " + ", ".join(f"{k} {v}" for k, v in stage_ms.items()))
    worst = np.nanmedian(ours_err, axis=0)
    order = np.argsort(-np.nan_to_num(worst))[:5]
    print("ours, worst bones (median deg): " + ", ".join(
        f"{ours_roles[i]} {worst[i]:.1f}" for i in order))
    summary = {"ours_frames_per_s": round(ours_fps, 2), "blender_frames_per_s": round(blender_fps, 2),
               "ratio": round(ours_fps / blender_fps, 2),
               "ratio_cpu_time": round(blender_cpu / ours_cpu, 2),
               "ratio_first": round(ratio_first, 2),
               "ours_ms": round(ours_wall * 1000, 2), "blender_ms": round(blender_wall * 1000, 2),
               "ours_first_ms": round(ours_times[0][0] * 1000, 2),
               "blender_first_ms": round(blender_times[0][0] * 1000, 2),
               "ours_root": args.ours_root or str(HERE.parent), "ours_median_deg": round(om, 3),
               "ours_p95_deg": round(op, 3), "blender_median_deg": round(bm, 3),
               "blender_p95_deg": round(bp, 3), "rig": args.rig, "sequence": name,
               "frames": frames, "bones_measured": len(ours_roles), "ours_stage_ms": stage_ms,
               "baseline": "bpy.ops.nla.bake visual keying of IK(+pole)/Damped Track on "
                           "keyed empties fitted to the rig",
               "direction_note": "*_median_deg/*_p95_deg: bone directions vs keypoint segments "
                                 "(not hand placement)"}
    keys = ("wrist_err_sw_median", "wrist_err_sw_p95", "handshape_deg_median", "handshape_deg_p95",
            "thumb_deg_median", "palm_deg_median", "palm_deg_p95", "contact_f1",
            "missing_jump_max_deg", "tracked_jump_max_deg", "wrist_new_violations",
            "wrist_new_excess_max_deg")
    for route_name in ("ours", "blender"):
        fid = FIDELITY.get(route_name, {})
        for key in keys:
            if key in fid:
                summary[f"{route_name}_{key}"] = round(float(fid[key]), 4)
    summary["contact_f1"] = summary.get("ours_contact_f1", 1.0)
    summary["untracked_share"] = round(float(FIDELITY.get("ours", {}).get("untracked_share", 0.0)), 4)
    for route_name in ("ours", "blender"):
        fid = FIDELITY.get(route_name, {})
        if "wrist_err_sw_median" in fid:
            print(f"{route_name:8s}: fidelity wrist {fid['wrist_err_sw_median']:.3f}/"
                  f"{fid['wrist_err_sw_p95']:.3f} sw, hand shape "
                  f"{fid.get('handshape_deg_median', float('nan')):.1f}/"
                  f"{fid.get('handshape_deg_p95', float('nan')):.1f} deg, thumb "
                  f"{fid.get('thumb_deg_median', float('nan')):.1f}, palm "
                  f"{fid.get('palm_deg_median', float('nan')):.1f} deg, contact F1 "
                  f"{fid['contact_f1']:.2f}, missing-data jump {fid['missing_jump_max_deg']:.0f} deg")
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
