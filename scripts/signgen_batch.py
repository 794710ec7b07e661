"""Headless batch: sentences or keypoint files in, baked characters (and exports, renders,
violation reports) out.

    blender -b --factory-startup --python scripts/signgen_batch.py -- --text "Hallo" --out out/
    python scripts/signgen_batch.py --input sentences.csv --rig char.glb --export bvh,glb --out out/
    python scripts/signgen_batch.py --keypoints clip.pose openpose_dir/ --render frames --out out/

Per item (id) in --out: ID.blend (the baked take), ID.bvh / ID.glb / ID.pose (--export),
ID_frames/frame_NNNN.png or ID.mp4 (--render), ID_violations.json; plus one summary.json.
Every file is written to a temporary name and renamed, so a crash never leaves half a file.
A failing item is recorded in summary.json and the others go on; the exit code is 0 only when
every item succeeded (1 otherwise, 2 for bad arguments).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RIG_SUFFIXES = (".blend", ".glb", ".gltf", ".fbx", ".vrm")
EXPORTS = {"bvh": 'BVH', "glb": 'GLB', "pose": 'POSE', "npz": 'NPZ'}


@dataclasses.dataclass
class Item:
    id: str
    text: str = ""
    language: str = ""
    keypoints: str = ""
    clip_index: int = 0


def script_args(argv: list[str]) -> list[str]:
    """The script's own arguments: after '--' when Blender passes them, else all of argv[1:]."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="signgen_batch", description=__doc__.split("\n\n")[0])
    src = p.add_argument_group("input (at least one)")
    src.add_argument("--text", action="append", default=[], help="a sentence (repeatable)")
    src.add_argument("--input", help="file: one sentence a line, or CSV id,text[,language]")
    src.add_argument("--keypoints", nargs="+", default=[],
                     help=".pose / .skels / .npz files or OpenPose JSON folders")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--rig", default="", help=".blend/.glb/.fbx/.vrm file, or 'rigify' "
                   "(default: SignGen's default character)")
    p.add_argument("--rig-object", default="", help="armature object name in the rig file")
    p.add_argument("--preset", default="AUTO", help="rig preset name (default: auto-detect)")
    p.add_argument("--sign-language", default="gsg", help="ISO 639-3 code (default gsg = DGS)")
    p.add_argument("--language", default="de", help="spoken language of the text (default de)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--start-frame", type=int, default=1)
    p.add_argument("--fps", type=float, default=0.0,
                   help="scene frame rate (default: keep the rig file's, 25 for new scenes)")
    p.add_argument("--nla", action="store_true", help="put each take on an NLA strip")
    p.add_argument("--checkpoint", default="", help="generator checkpoint (default: bundled)")
    p.add_argument("--backend", default="auto", choices=("auto", "onnx", "torch"))
    p.add_argument("--symmetry", default="AUTO", choices=("AUTO", "ON", "OFF"))
    p.add_argument("--kals-limits", default="calibrated", choices=("calibrated", "anatomical"),
                   help="KALS angle limits: calibrated (training percentiles, default) or "
                   "anatomical (textbook ranges)")
    p.add_argument("--export", default="", help="comma list of bvh,glb,pose,npz")
    p.add_argument("--render", default="", choices=("", "frames", "movie"),
                   help="render PNG frames or an MP4 movie of each take")
    p.add_argument("--engine", default="workbench", choices=("workbench", "cycles"))
    p.add_argument("--resolution", default="480x360", help="WxH of renders")
    p.add_argument("--frame-step", type=int, default=1, help="render every Nth frame")
    p.add_argument("--max-frames", type=int, default=0,
                   help="render at most this many frames (0 = all)")
    p.add_argument("--mark-violations", action="store_true",
                   help="red spheres on bones while they break a KALS rule (shows in renders)")
    p.add_argument("--no-blend", action="store_true", help="do not save ID.blend")
    return p


def parse(argv: list[str]) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(script_args(argv))
    if not (args.text or args.input or args.keypoints):
        parser.error("give --text, --input or --keypoints")
    bad = [e for e in filter(None, args.export.split(",")) if e.strip().lower() not in EXPORTS]
    if bad:
        parser.error(f"--export: unknown format(s) {bad}; choose from {sorted(EXPORTS)}")
    if args.rig and args.rig != "rigify":
        if not args.rig.lower().endswith(RIG_SUFFIXES):
            parser.error(f"--rig {args.rig}: expected {', '.join(RIG_SUFFIXES)} or 'rigify'")
        if not os.path.isfile(args.rig):
            parser.error(f"--rig {args.rig}: file not found")
    try:
        w, h = (int(v) for v in args.resolution.lower().split("x"))
        args.resolution = (w, h)
    except ValueError:
        parser.error(f"--resolution {args.resolution}: expected WxH, e.g. 480x360")
    return args


def _safe_id(text: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in text.strip())
    return keep.strip("._")[:60] or "item"


def _clip_count(path: str) -> int:
    """How many clips a keypoint file holds (1 when it cannot be read: the item then fails
    with the reader's own message)."""
    if not path.lower().endswith(".skels"):
        return 1
    try:
        from signgen.core.io import load_keypoints
        return max(len(load_keypoints(path)), 1)
    except Exception:  # noqa: BLE001 - reported per item later
        return 1


def read_items(args: argparse.Namespace) -> list[Item]:
    """Every item to produce, with unique ids, in input order."""
    items: list[Item] = [Item(id=f"text_{k + 1:03d}", text=t) for k, t in enumerate(args.text)]
    if args.input:
        path = Path(args.input)
        if not path.is_file():
            raise SystemExit(f"signgen_batch: --input {path}: file not found")
        lines = path.read_text(encoding="utf-8-sig").splitlines()
        if path.suffix.lower() == ".csv":
            rows = [r for r in csv.reader(lines) if r and any(c.strip() for c in r)]
            if rows and [c.strip().lower() for c in rows[0][:2]] == ["id", "text"]:
                rows = rows[1:]
            for n, row in enumerate(rows, 1):
                if len(row) < 2:
                    raise SystemExit(f"signgen_batch: {path} row {n}: expected id,text[,language]")
                items.append(Item(id=_safe_id(row[0]), text=row[1].strip(),
                                  language=row[2].strip() if len(row) > 2 else ""))
        else:
            for n, line in enumerate(lines, 1):
                if line.strip():
                    items.append(Item(id=f"{path.stem}_{n:03d}", text=line.strip()))
    for kp in args.keypoints:
        stem = _safe_id(Path(kp.rstrip("/\\")).stem)
        clips = _clip_count(kp)
        if clips > 1:  # a .skels file holds one clip a line: one item each
            items += [Item(id=f"{stem}_{k + 1:03d}", keypoints=kp, clip_index=k)
                      for k in range(clips)]
        else:
            items.append(Item(id=stem, keypoints=kp))
    seen: dict[str, int] = {}
    for item in items:  # ids become file names: make them unique
        if item.id in seen:
            seen[item.id] += 1
            item.id = f"{item.id}_{seen[item.id]}"
        else:
            seen[item.id] = 1
    return items


def write_json_atomic(data: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, ensure_ascii=False), encoding="utf-8")
    os.replace(tmp, path)


# --------------------------------------------------------------------------- Blender side

def bootstrap() -> Any:
    """Load the extension from this checkout and register it (as Blender would)."""
    sys.path.insert(0, str(ROOT))
    import signgen_bootstrap
    package = signgen_bootstrap.load_package()
    import bpy
    if not hasattr(bpy.types.Scene, "signgen"):
        package.register()
    return package


def _pick_armature(bpy: Any, name: str) -> Any:
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != 'ARMATURE':
            raise RuntimeError(f"the rig file has no armature object {name!r}")
        return obj
    armatures = [o for o in bpy.context.scene.objects if o.type == 'ARMATURE']
    if not armatures:
        raise RuntimeError("the rig file holds no armature")
    return max(armatures, key=lambda o: len(o.data.bones))  # the deform rig, not a metarig


def prepare_base_scene(args: argparse.Namespace, workdir: Path) -> tuple[Path, str]:
    """Build the scene every item starts from once (the rig imported, or the default character
    generated), save it, and return (its path, the armature's name)."""
    import bpy
    rig_path = args.rig
    if rig_path.lower().endswith(".blend"):
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(rig_path), load_ui=False)
    else:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        if not rig_path or rig_path == "rigify":
            # Generated once per Blender version and character code, then appended (~15 s -> <1 s).
            from signgen.app.blender.character_cache import add_default_character
            add_default_character(bpy.context, with_body=not rig_path)
        elif rig_path.lower().endswith((".glb", ".gltf", ".vrm")):
            bpy.ops.import_scene.gltf(filepath=os.path.abspath(rig_path))
        elif rig_path.lower().endswith(".fbx"):
            bpy.ops.import_scene.fbx(filepath=os.path.abspath(rig_path))
        if not args.fps:
            bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 25, 1.0
    if args.fps:
        bpy.context.scene.render.fps = int(round(args.fps))
        bpy.context.scene.render.fps_base = round(args.fps) / args.fps
    rig = _pick_armature(bpy, args.rig_object)
    if rig.mode != 'OBJECT':
        bpy.context.view_layer.objects.active = rig
        bpy.ops.object.mode_set(mode='OBJECT')
    base = workdir / "base.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(base), copy=True, compress=False)
    return base, rig.name


def _take_options(args: argparse.Namespace) -> Any:
    from signgen.app.take import TakeOptions
    return TakeOptions(start_frame=args.start_frame, fps_mode='KEEP',
                       output_mode='NLA' if args.nla else 'ACTION', preset=args.preset,
                       symmetry_check=args.symmetry, kals_limits=args.kals_limits.upper(),
                       highlight=True,
                       highlight_spheres=args.mark_violations)


def _keypoints(item: Item, args: argparse.Namespace) -> tuple[Any, list]:
    from signgen.app import take as pipeline
    if item.keypoints:
        seq, _count = pipeline.load_keypoint_file(item.keypoints, item.clip_index)
        if abs(args.speed - 1.0) > 1e-6:
            seq = seq.copy(fps=seq.fps * args.speed)
        return seq, []
    return pipeline.generate_keypoints(
        item.text, sign_language=args.sign_language, spoken_language=item.language or
        args.language, seed=args.seed, speed=args.speed, checkpoint=args.checkpoint,
        backend=args.backend)


def run_item(item: Item, args: argparse.Namespace, base: Path, rig_name: str,
             out: Path) -> dict:
    import bpy
    from signgen.core.kals import spans_to_json
    from signgen.app import take as pipeline
    from signgen.operators.io_ops import SUFFIX, export_take
    record: dict[str, Any] = {"id": item.id, "status": "failed", "error": "", "files": [],
                              "text": item.text, "keypoints": item.keypoints}
    bpy.ops.wm.open_mainfile(filepath=str(base), load_ui=False)
    context = bpy.context
    scene = context.scene
    rig = bpy.data.objects[rig_name]
    seq, words = _keypoints(item, args)
    pipeline.store_sequence(scene, seq, item.id)
    take = pipeline.retarget_and_bake(context, rig, seq, _take_options(args),
                                      action_name=f"SignGen {item.id}")
    record.update(preset=take.match.preset_name, detected_preset=take.match.detected_name,
                  action=take.action.name, frame_start=take.frame_start,
                  frame_end=take.frame_end, frames=take.frame_end - take.frame_start + 1,
                  source_frames=seq.num_frames, scene_fps=take.scene_fps,
                  kals_spans=len(take.spans), kvr=round(float(take.kals.kvr), 4),
                  kals_limits=args.kals_limits)
    for layer in ("source", "rig"):  # both KALS layers: the keypoints and the baked rig
        result = take.kals.layer(layer)
        record[f"kals_spans_{layer}"] = len(take.kals.layer_spans(layer))
        record[f"kvr_{layer}"] = round(float(result.kvr), 4) if result is not None else None
    if words:
        record["words"] = [{"word": w, "kind": k} for w, k in words]

    violations = out / f"{item.id}_violations.json"
    scale = take.scene_fps / seq.fps
    spans = spans_to_json(take.spans)
    for span in spans:
        span["scene_frame_start"] = take.frame_start + int(round(span["start"] * scale))
        span["scene_frame_end"] = take.frame_start + int(round(span["end"] * scale))
    write_json_atomic({"id": item.id, "rig": rig.name, "preset": take.match.preset_name,
                       "kals_limits": args.kals_limits, "kvr": record["kvr"],
                       "kvr_source": record["kvr_source"], "kvr_rig": record["kvr_rig"],
                       "spans": spans}, violations)
    record["files"].append(violations.name)

    for fmt in filter(None, (e.strip().lower() for e in args.export.split(","))):
        final = out / f"{item.id}{SUFFIX[EXPORTS[fmt]]}"
        tmp = out / f".{item.id}.tmp{SUFFIX[EXPORTS[fmt]]}"
        export_take(context, EXPORTS[fmt], str(tmp), rig)
        os.replace(tmp, final)
        record["files"].append(final.name)

    if args.render:
        from signgen.app.blender import render
        frames = list(range(take.frame_start, take.frame_end + 1, max(args.frame_step, 1)))
        if args.max_frames > 0 and len(frames) > args.max_frames:
            picks = [round(i * (len(frames) - 1) / max(args.max_frames - 1, 1))
                     for i in range(args.max_frames)]
            frames = [frames[i] for i in sorted(set(picks))]
        render.setup_render(scene, args.engine, args.resolution)
        render.frame_upper_body(scene, rig, take.match.bone_map,
                                frames[:: max(1, len(frames) // 12)] or frames)
        if args.render == "frames":
            written = render.render_frames(scene, frames, str(out / f"{item.id}_frames"))
            record["files"] += [str(Path(p).relative_to(out)) for p in written]
        else:
            scene.frame_start, scene.frame_end = frames[0], frames[-1]
            scene.frame_step = max(args.frame_step, 1)
            record["files"].append(Path(render.render_movie(
                scene, str(out / f"{item.id}.mp4"))).name)

    if not args.no_blend:
        final = out / f"{item.id}.blend"
        tmp = out / f".{item.id}.tmp.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=True)
        os.replace(tmp, final)
        record["files"].append(final.name)
    record["status"] = "ok"
    return record


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv if argv is None else argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bootstrap()
    items = read_items(args)
    from signgen.app.take import SignGenError
    summary: dict[str, Any] = {"items": [], "ok": 0, "failed": 0, "rig": args.rig or "default"}
    with tempfile.TemporaryDirectory(prefix="signgen_batch_") as workdir:
        started = time.perf_counter()
        try:
            base, rig_name = prepare_base_scene(args, Path(workdir))
        except Exception as exc:  # noqa: BLE001 - no rig: every item fails for the same reason
            reason = f"cannot prepare the rig {args.rig or 'default character'}: {exc}"
            print(f"signgen_batch: {reason}", file=sys.stderr)
            summary["items"] = [{"id": i.id, "status": "failed", "error": reason, "files": []}
                                for i in items]
            summary["failed"] = len(items)
            write_json_atomic(summary, out / "summary.json")
            return 1
        summary["rig_object"] = rig_name
        summary["setup_s"] = round(time.perf_counter() - started, 3)
        for item in items:
            t0 = time.perf_counter()
            try:
                record = run_item(item, args, base, rig_name, out)
            except SignGenError as exc:
                record = {"id": item.id, "status": "failed", "error": str(exc), "files": []}
            except Exception as exc:  # noqa: BLE001 - report, keep going with the next item
                traceback.print_exc()
                record = {"id": item.id, "status": "failed",
                          "error": f"{type(exc).__name__}: {exc}", "files": []}
            record["seconds"] = round(time.perf_counter() - t0, 3)
            summary["items"].append(record)
            summary["ok" if record["status"] == "ok" else "failed"] += 1
            print(f"signgen_batch: {item.id}: {record['status']}"
                  f"{' - ' + record['error'] if record.get('error') else ''}", flush=True)
            write_json_atomic(summary, out / "summary.json")
    write_json_atomic(summary, out / "summary.json")
    return 0 if summary["failed"] == 0 else 1


if __name__ == "__main__":
    # Also inside `blender -b --python`: SystemExit ends Blender with this status.
    sys.exit(main())
