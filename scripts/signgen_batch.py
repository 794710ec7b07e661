"""Headless batch: sentences or keypoint files in, baked characters (and exports, renders,
violation reports) out.

    blender -b --factory-startup --python scripts/signgen_batch.py -- --text "Hallo" --out out/
    python scripts/signgen_batch.py --input sentences.csv --rig char.glb --export bvh,glb --out out/
    python scripts/signgen_batch.py --keypoints clip.pose openpose_dir/ --render frames --out out/
    python scripts/signgen_batch.py --video signer.mp4 --out out/
    python scripts/signgen_batch.py --text "hello mother" --sign-language ase --lexicon asl/ --out out/

Per item (id) in --out: ID.blend (the baked take), ID.bvh / ID.glb / ID.pose (--export),
ID_frames/frame_NNNN.png or ID.mp4 (--render), ID_violations.json, ID_holistic.pose (--video:
the MediaPipe Holistic landmarks); plus one summary.json (per text item: each word's kind and
the lexicon file or letters it came from).
Every file is written to a temporary name and renamed, so a crash never leaves half a file.
A failing item is recorded in summary.json and the others go on; the exit code is 0 only when
every item succeeded (1 otherwise, 2 for bad arguments: one line on stderr, nothing created).
Ctrl-C (SIGINT) stops the batch at once, whichever step it lands in (planning, baking, an
exporter, the renderer): the interrupted item's files are removed, summary.json lists the
items that finished plus `interrupted` (item, step, removed files), and the exit code is 130.
Each step prints `signgen_batch: ID: STEP` on stdout (flushed) as it starts.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RIG_SUFFIXES = (".blend", ".glb", ".gltf", ".fbx", ".vrm")
EXPORTS = {"bvh": 'BVH', "glb": 'GLB', "pose": 'POSE', "npz": 'NPZ'}


EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


@dataclasses.dataclass
class Item:
    id: str
    text: str = ""
    language: str = ""
    keypoints: str = ""
    clip_index: int = 0
    video: str = ""
    error: str = ""     # an input row that cannot become an item: it fails, the others go on


class _Parser(argparse.ArgumentParser):
    """argparse with ONE line for a bad argument (not the usage block), exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (--help for usage)\n")


def script_args(argv: list[str]) -> list[str]:
    """The script's own arguments: after '--' when Blender passes them, else all of argv[1:]."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="signgen_batch", description=__doc__.split("\n\n")[0])
    src = p.add_argument_group("input (at least one)")
    src.add_argument("--text", action="append", default=[], help="a sentence (repeatable)")
    src.add_argument("--input", help="file: one sentence a line, or CSV id,text[,language]")
    src.add_argument("--keypoints", nargs="+", default=[],
                     help=".pose / .skels / .npz / landmark .json files or OpenPose JSON folders")
    src.add_argument("--video", nargs="+", default=[],
                     help="videos of a signer (MediaPipe Holistic; needs mediapipe==0.10.21)")
    p.add_argument("--lexicon", action="append", default=[],
                   help="extra lexicon folder (index.csv + .pose, e.g. from "
                   "scripts/build_lexicon.py), searched first (repeatable)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--rig", default="", help=".blend/.glb/.fbx/.vrm file, or 'rigify' "
                   "(default: SignGen's default character)")
    p.add_argument("--rig-object", default="", help="armature object name in the rig file")
    p.add_argument("--preset", default="AUTO", help="rig preset name (default: auto-detect)")
    p.add_argument("--sign-language", default="gsg", help="ISO 639-3 code (default gsg = DGS)")
    p.add_argument("--language", default="auto",
                   help="spoken language the text is written in: de, en, zh, ... (numbers are "
                   "spelled out in it, capitals read by its rules); a CSV row's third column "
                   "overrides it (default auto: the sign language's)")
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
    p.add_argument("--arm-mode", default="place", choices=("place", "direction", "reach"),
                   help="how the arms are posed: place (the wrist where the signer's is, in "
                   "the rig's proportions; default), direction (bone directions copied) or "
                   "reach (the wrist relative to the shoulders in shoulder widths)")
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
    if not (args.text or args.input or args.keypoints or args.video):
        parser.error("give --text, --input, --keypoints or --video")
    missing = [d for d in args.lexicon if not os.path.isfile(os.path.join(d, "index.csv"))]
    if missing:
        parser.error(f"--lexicon {missing[0]}: no index.csv in that folder")
    # Everything below is checked before anything is created (the --out folder included).
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        parser.error(f"--out {args.out}: is a file, not a folder; name a folder (it is created "
                     "when missing)")
    if args.input and not os.path.isfile(args.input):
        parser.error(f"--input {args.input}: file not found")
    missing = [k for k in args.keypoints if not os.path.exists(k)]
    if missing:
        parser.error(f"--keypoints {missing[0]}: file or folder not found")
    missing = [v for v in args.video if not os.path.isfile(v)]
    if missing:
        parser.error(f"--video {missing[0]}: file not found")
    if args.checkpoint and not os.path.isfile(args.checkpoint):
        parser.error(f"--checkpoint {args.checkpoint}: file not found")
    for flag, value, low in (("--speed", args.speed, 0.0), ("--fps", args.fps, -1e-9)):
        if not (value > low and value < 1e4):  # also catches nan
            parser.error(f"{flag} {value:g}: must be a positive number")
    if abs(args.start_frame) > 1048574:  # Blender's frame limit (MAXFRAME)
        parser.error(f"--start-frame {args.start_frame}: must lie within +-1048574")
    if args.frame_step < 1:
        parser.error(f"--frame-step {args.frame_step}: must be 1 or more")
    if args.max_frames < 0:
        parser.error(f"--max-frames {args.max_frames}: must be 0 (all) or more")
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
        if not (0 < w <= 16384 and 0 < h <= 16384):
            raise ValueError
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
        items += _input_items(Path(args.input))
    for kp in args.keypoints:
        stem = _safe_id(Path(kp.rstrip("/\\")).stem)
        clips = _clip_count(kp)
        if clips > 1:  # a .skels file holds one clip a line: one item each
            items += [Item(id=f"{stem}_{k + 1:03d}", keypoints=kp, clip_index=k)
                      for k in range(clips)]
        else:
            items.append(Item(id=stem, keypoints=kp))
    items += [Item(id=_safe_id(Path(v).stem), video=v) for v in args.video]
    seen: dict[str, int] = {}
    for item in items:  # ids become file names: make them unique
        if item.id in seen:
            seen[item.id] += 1
            item.id = f"{item.id}_{seen[item.id]}"
        else:
            seen[item.id] = 1
    return items


def _input_items(path: Path) -> list[Item]:
    """Items of an --input file: one sentence a line, or (.csv) id,text[,language] rows.
    A row that is not id,text becomes a failing item naming the file's line."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"--input {path}: cannot read it as UTF-8 text ({exc})") from exc
    items: list[Item] = []
    if path.suffix.lower() != ".csv":
        for n, line in enumerate(text.splitlines(), 1):
            if line.strip():
                items.append(Item(id=f"{path.stem}_{n:03d}", text=line.strip()))
        return items
    reader = csv.reader(text.splitlines())
    first, line = True, 0
    for row in reader:
        start, line = line + 1, reader.line_num  # the file's line (a quoted row may span more)
        if not row or not any(c.strip() for c in row):
            continue
        if first and [c.strip().lower() for c in row[:2]] == ["id", "text"]:
            first = False
            continue
        first = False
        if len(row) < 2 or not row[0].strip():
            items.append(Item(id=_safe_id(row[0]) if row[0].strip() else
                              f"{path.stem}_line_{start}",
                              error=f"{path.name} line {start}: expected id,text[,language], got "
                              f"{len(row)} column{'s' if len(row) != 1 else ''}"
                              f"{'' if row[0].strip() else ' with no id'}"))
            continue
        items.append(Item(id=_safe_id(row[0]), text=row[1].strip(),
                          language=row[2].strip() if len(row) > 2 else ""))
    return items


def check_names(args: argparse.Namespace, items: list[Item]) -> None:
    """--preset and (for sentence items) --sign-language must name something SignGen knows:
    else every item would fail for the same reason."""
    if args.preset not in ("", "AUTO"):
        from signgen.rigs.presets import load_presets
        names = [p.name for p in load_presets()]
        if args.preset not in names:
            raise UsageError(f"--preset {args.preset!r}: unknown; choose from "
                             f"{', '.join(repr(n) for n in names)} (or leave it out to detect)")
    if any(item.text for item in items):
        from signgen.planner.planner import PlanError, check_sign_language, check_spoken_language
        try:
            check_sign_language(args.sign_language)
        except Exception as exc:  # noqa: BLE001 - LexiconError: its message lists the codes
            raise UsageError(f"--sign-language: {exc}") from None
        try:
            check_spoken_language(args.language)
        except PlanError:
            raise UsageError(f"--language {args.language!r}: expected a 2- or 3-letter "
                             "language code (de, en, zh, ...) or auto") from None


class UsageError(Exception):
    """A bad argument found after parsing (exit code 2, one line, nothing created)."""


def write_json_atomic(data: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, ensure_ascii=False), encoding="utf-8")
    os.replace(tmp, path)


# --------------------------------------------------------------------------- Blender side

def bootstrap() -> Any:
    """Load the extension from this checkout. Takes need no registration (app/ is UI-free);
    `show_in_panel` registers it only to save the panel's fields into the .blend."""
    sys.path.insert(0, str(ROOT))
    import signgen_bootstrap
    return signgen_bootstrap.load_package()


def show_in_panel(scene: Any, take: Any, label: str) -> None:
    """Put the take into the SignGen panel's fields (last take, KVRs, violations list), as
    Sign does in Blender, so the saved .blend opens with them. Those fields are the add-on's
    scene properties, which exist only while it is registered: that is the one reason the
    batch registers the add-on (once, before the first .blend is saved)."""
    import bpy
    from signgen.operators.common import show_take
    if not hasattr(bpy.types.Scene, "signgen"):
        sys.modules["signgen"].register()
    show_take(scene.signgen, take)
    scene.signgen.keypoints_label = label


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
                       arm_mode=args.arm_mode.upper(),
                       highlight=True,
                       highlight_spheres=args.mark_violations)


def _keypoints(item: Item, args: argparse.Namespace, out: Path) -> tuple[Any, list]:
    from signgen.app import keypoints
    if item.video:
        from signgen.app.video_import import import_video_file
        seq = import_video_file(item.video, out / f"{item.id}_holistic.pose")
        if abs(args.speed - 1.0) > 1e-6:
            seq = seq.copy(fps=seq.fps * args.speed)
        return seq, []
    if item.keypoints:
        seq, _count = keypoints.load_keypoint_file(item.keypoints, item.clip_index)
        if abs(args.speed - 1.0) > 1e-6:
            seq = seq.copy(fps=seq.fps * args.speed)
        return seq, []
    return keypoints.generate_keypoints(
        item.text, sign_language=args.sign_language, seed=args.seed, speed=args.speed,
        checkpoint=args.checkpoint, backend=args.backend, lexicon_dirs=tuple(args.lexicon),
        spoken_language=item.language or args.language)


def word_sources(seq: Any) -> list[dict]:
    """Per planned word: its kind and where its signing came from (the lexicon file, the
    letters' files, or the generator), from the planner's meta["plan"]."""
    out = []
    for item in seq.meta.get("plan", []):
        entry = {"text": item["text"], "words": item["words"], "kind": item["kind"]}
        if item["kind"] == "fingerspelled":
            entry["letters"] = [{"letter": l["letter"], "source": l["source"]}
                                for l in item.get("letters", [])]
        else:
            entry["source"] = item.get("source", "generator")
        out.append(entry)
    return out


def run_item(item: Item, args: argparse.Namespace, base: Path, rig_name: str,
             out: Path, step: Any = None) -> dict:
    """Produce one item's files in `out`; `step(name)` is called as each step starts."""
    step = step or (lambda _name: None)
    if item.error:
        raise ItemError(item.error)
    import bpy
    from signgen.app import keypoints
    from signgen.app.export import SUFFIX, export_take
    from signgen.app.take import retarget_and_bake
    from signgen.core.kals import spans_to_json
    record: dict[str, Any] = {"id": item.id, "status": "failed", "error": "", "files": [],
                              "text": item.text, "keypoints": item.keypoints or item.video}
    step("opening the rig")
    bpy.ops.wm.open_mainfile(filepath=str(base), load_ui=False)
    context = bpy.context
    scene = context.scene
    rig = bpy.data.objects[rig_name]
    step("reading keypoints" if (item.keypoints or item.video) else "planning")
    seq, words = _keypoints(item, args, out)
    step("baking")
    keypoints.store_sequence(scene, seq)  # the clip the .pose / .npz exports write
    take = retarget_and_bake(context, rig, seq, _take_options(args),
                             action_name=f"SignGen {item.id}")
    record.update(preset=take.match.preset_name, detected_preset=take.match.detected_name,
                  action=take.action.name, frame_start=take.frame_start,
                  frame_end=take.frame_end, frames=take.frame_end - take.frame_start + 1,
                  source_frames=seq.num_frames, scene_fps=take.scene_fps,
                  kals_spans=len(take.spans), kvr=round(float(take.kals.kvr), 4),
                  kals_limits=args.kals_limits, arm_mode=args.arm_mode)
    if take.warnings:
        record["warnings"] = take.warnings
    if take.untracked:  # not violations: frames the source did not see a hand in
        record["untracked_spans"] = len(take.untracked)
    for layer in ("source", "rig"):  # both KALS layers: the keypoints and the baked rig
        result = take.kals.layer(layer)
        record[f"kals_spans_{layer}"] = len(take.kals.layer_spans(layer))
        record[f"kvr_{layer}"] = round(float(result.kvr), 4) if result is not None else None
    if words:
        record["words"] = [{"word": w, "kind": k} for w, k in words]
        record["plan"] = word_sources(seq)
    if "finger_depth_mirrored" in seq.meta:  # MediaPipe sources (core.finger_depth)
        record["finger_depth_mirrored"] = int(seq.meta["finger_depth_mirrored"])
    if item.video:
        record["hand_detected"] = seq.meta.get("hand_detected", {})
        record["files"].append(f"{item.id}_holistic.pose")

    violations = out / f"{item.id}_violations.json"
    scale = take.frame_scale  # scene frames per clip frame, as the panel maps them
    spans = spans_to_json(take.spans)
    for span in spans:
        span["scene_frame_start"] = take.frame_start + int(round(span["start"] * scale))
        span["scene_frame_end"] = take.frame_start + int(round(span["end"] * scale))
    from signgen.core import violations as viol
    record["kals_violations"] = len(take.violations)  # merged rows, as the panel lists them
    write_json_atomic({"id": item.id, "rig": rig.name, "preset": take.match.preset_name,
                       "kals_limits": args.kals_limits, "kvr": record["kvr"],
                       "kvr_source": record["kvr_source"], "kvr_rig": record["kvr_rig"],
                       "spans": spans,
                       "violations": viol.records(take.violations, take.frame_start, scale),
                       "summary": [s.to_dict() for s in viol.summarize(take.violations)],
                       "untracked": take.untracked}, violations)
    record["files"].append(violations.name)

    for fmt in filter(None, (e.strip().lower() for e in args.export.split(","))):
        final = out / f"{item.id}{SUFFIX[EXPORTS[fmt]]}"
        tmp = out / f".{item.id}.tmp{SUFFIX[EXPORTS[fmt]]}"
        step(f"exporting {fmt}")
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
        step("rendering")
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
        show_in_panel(scene, take, item.id)
        final = out / f"{item.id}.blend"
        tmp = out / f".{item.id}.tmp.blend"
        step("saving")
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=True)
        os.replace(tmp, final)
        record["files"].append(final.name)
    record["status"] = "ok"
    return record


class ItemError(Exception):
    """An item that cannot be produced (bad input row): recorded as failed, the batch goes on."""


class Interrupted:
    """Ctrl-C: the handler sets `hit` and raises KeyboardInterrupt where Python runs next. Blender's
    exporters catch that and bpy.ops hands it back as RuntimeError (or a CANCELLED result), so
    whatever an item raises while `hit` is set counts as the interrupt, not as a failed item."""

    hit = False

    @classmethod
    def handler(cls, _signum: int, _frame: Any) -> None:
        cls.hit = True
        raise KeyboardInterrupt

    @classmethod
    def check(cls) -> None:
        if cls.hit:  # a step swallowed the KeyboardInterrupt: stop anyway
            raise KeyboardInterrupt


class _signals_held:
    """Hold SIGINT back (delivered on exit) while the summary and `current` change together."""

    def __enter__(self) -> None:
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    def __exit__(self, *_exc: Any) -> None:
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _item_entries(out: Path, item_id: str) -> list[Path]:
    """Top-level entries of `out` an item writes: ID.ext, ID_*, .ID.tmp.ext."""
    return [p for p in out.iterdir() if p.name.startswith(f".{item_id}.") or (
        p.name.startswith(item_id) and p.name[len(item_id):len(item_id) + 1] in (".", "_"))]


def remove_item_files(out: Path, item_id: str, since: float, existed: set[str]) -> list[str]:
    """Delete what an unfinished item wrote: entries new since it started, and entries of a
    re-used folder (ID_frames) written since `since`. Returns the names removed."""
    removed: list[str] = []
    for entry in _item_entries(out, item_id):
        new = entry.name not in existed
        if entry.is_dir() and not entry.is_symlink():
            if new:
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry.name + "/")
                continue
            for f in entry.rglob("*"):
                if f.is_file() and f.stat().st_mtime >= since:
                    f.unlink()
                    removed.append(str(f.relative_to(out)))
        elif new or entry.lstat().st_mtime >= since:
            entry.unlink()
            removed.append(entry.name)
    return sorted(removed)


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv if argv is None else argv)
    out = Path(args.out)
    bootstrap()  # the package, for reading and checking items (no bpy needed yet)
    try:
        items = read_items(args)
        check_names(args, items)
    except UsageError as exc:
        print(f"signgen_batch: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    summary: dict[str, Any] = {"items": [], "ok": 0, "failed": 0, "rig": args.rig or "default"}
    current = {"id": None, "step": "starting Blender", "t0": time.time(), "existed": set(),
               "out_ready": False}

    def step(name: str) -> None:
        Interrupted.check()
        current["step"] = name
        print(f"signgen_batch: {current['id'] or '-'}: {name}", flush=True)

    previous = signal.signal(signal.SIGINT, Interrupted.handler)
    try:
        return _run(args, items, out, summary, current, step)
    except UsageError as exc:
        print(f"signgen_batch: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        removed = []
        if current["id"] is not None:
            removed = remove_item_files(out, current["id"], current["t0"], current["existed"])
        summary["interrupted"] = {"id": current["id"], "step": current["step"],
                                  "removed": removed}
        if current["out_ready"]:  # stopped before --out was made: nothing is created
            write_json_atomic(summary, out / "summary.json")
        print(f"signgen_batch: interrupted (Ctrl-C) while {current['step']}"
              f"{' of ' + current['id'] if current['id'] else ''}; "
              f"{len(removed)} unfinished file(s) removed; summary.json lists the "
              f"{len(summary['items'])} item(s) that finished", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    finally:
        # None: the handler in place was not set from Python (the Blender binary's own C
        # handler); Python cannot put that back, so Ctrl-C from here on ends the process.
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)


def _run(args: argparse.Namespace, items: list[Item], out: Path, summary: dict, current: dict,
         step: Any) -> int:
    step("preparing the rig")
    from signgen.app.errors import SignGenError
    with tempfile.TemporaryDirectory(prefix="signgen_batch_") as workdir:
        started = time.perf_counter()
        try:  # before --out exists: a rig that cannot be used is a bad argument, nothing made
            base, rig_name = prepare_base_scene(args, Path(workdir))
        except Exception as exc:  # noqa: BLE001 - importers raise anything; one line of it
            Interrupted.check()
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
            raise UsageError(f"--rig {args.rig or 'default character'}: cannot prepare the rig: "
                             f"{first}") from None
        Interrupted.check()
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot create the folder ({exc.strerror or exc})"
                             ) from None
        current["out_ready"] = True
        summary["rig_object"] = rig_name
        summary["setup_s"] = round(time.perf_counter() - started, 3)
        for item in items:
            t0 = time.perf_counter()
            current.update(id=item.id, t0=time.time() - 1e-3,
                           existed={p.name for p in _item_entries(out, item.id)})
            try:
                record = run_item(item, args, base, rig_name, out, step)
                Interrupted.check()
            except Exception as exc:  # noqa: BLE001 - report, keep going with the next item
                Interrupted.check()   # an exporter turned Ctrl-C into a RuntimeError
                if isinstance(exc, (SignGenError, ItemError)):
                    error = str(exc)
                else:
                    traceback.print_exc()
                    error = f"{type(exc).__name__}: {exc}"
                removed = remove_item_files(out, item.id, current["t0"], current["existed"])
                record = {"id": item.id, "status": "failed", "error": error, "files": []}
                if removed:
                    record["removed"] = removed
            record["seconds"] = round(time.perf_counter() - t0, 3)
            with _signals_held():  # finished: listed and no longer 'current', in one go
                summary["items"].append(record)
                summary["ok" if record["status"] == "ok" else "failed"] += 1
                current["id"] = None
                write_json_atomic(summary, out / "summary.json")
            print(f"signgen_batch: {item.id}: {record['status']}"
                  f"{' - ' + record['error'] if record.get('error') else ''}", flush=True)
    write_json_atomic(summary, out / "summary.json")
    return 0 if summary["failed"] == 0 else EXIT_FAILED


def _leave_old_bpy_module(status: int) -> None:
    """bpy 4.x as a Python MODULE does not survive interpreter exit once an add-on's panels
    were registered (Rigify's, by the default character): 4.2.23 segfaults (gdb: its SpaceType
    destructor calls bpy_class_free after Python is finalised, PyThreadState_New(interp=0)),
    4.5.17 hangs there. Everything is written and flushed by then, so leave without that
    teardown. The Blender binary and the 5.x modules exit normally."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and not bpy.app.binary_path and tuple(bpy.app.version) < (5, 0, 0):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


if __name__ == "__main__":
    # Also inside `blender -b --python`: SystemExit ends Blender with this status.
    code = main()
    _leave_old_bpy_module(code)
    sys.exit(code)
