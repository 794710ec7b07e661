"""KALS wrist-angle spans of one take, source layer against rig layer (issue 9's wrist check).

    .venv/bin/python scripts/measure_wrist_layers.py [--text "..."] [--keypoints FILE --index I]
        [--rig ../shared/rigs/mpfb_game_engine.glb|rigify|default] [--arm-mode place|direction|reach]

Makes one take as the panel does (Generate + Retarget & Bake, i.e. Sign, for --text, default
the bench sentence; Retarget & Bake for --keypoints) on the rig, then prints every wrist flexion / deviation span of the
take's KALS check per layer with its peak (degrees past the limit), and in the last line one
JSON object: per layer the spans, the flagged frames and the worst peak, and the rig's wrist
frames the source does not flag ("rig_only_frames"). --rig default: SignGen's own character;
issue 9's sentence is --text "und nun die wettervorhersage für morgen. #Anna" --rig default.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

package = signgen_bootstrap.load_package()

import bpy  # noqa: E402

from signgen.app import take as pipeline  # noqa: E402
from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.core.io import load_keypoints  # noqa: E402

SENTENCE = ("im nordwesten bleibt es heute nacht meist trocken sonst muss mit teilweise "
            "kräftigen schauern gerechnet werden örtlich mit blitz und donner .")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--text", default=SENTENCE)
    ap.add_argument("--keypoints", type=Path)
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--rig", default=str(signgen_bootstrap.SHARED / "rigs" / "mpfb_game_engine.glb"))
    ap.add_argument("--arm-mode", default="place", choices=("place", "direction", "reach"))
    args = ap.parse_args(argv)
    if args.rig == "default":           # SignGen's own character (Add Default Character)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        if not hasattr(bpy.types.Scene, "signgen"):
            package.register()
        bpy.ops.signgen.add_default_character()
        rig = bpy.data.objects["SignGen Character"]
    else:
        rig = load_rig_scene(args.rig)
        if not hasattr(bpy.types.Scene, "signgen"):
            package.register()
    settings = bpy.context.scene.signgen
    settings.target_rig = rig
    settings.fps_mode = 'SET'    # scene frames = clip frames: both layers frame by frame
    if hasattr(settings, "arm_mode"):
        settings.arm_mode = args.arm_mode.upper()
    from signgen.app.keypoints import stored_sequence
    from signgen.operators.common import take_options
    if args.keypoints:
        seq = load_keypoints(args.keypoints)[args.index]
    else:   # the Sign button's first half (generate and store the clip), then its take
        settings.text = args.text
        if bpy.ops.signgen.generate() != {'FINISHED'}:
            raise SystemExit("Generate did not finish")
        seq = stored_sequence(bpy.context.scene)
    spans = pipeline.retarget_and_bake(bpy.context, rig, seq, take_options(bpy.context)).spans
    out: dict = {"rig_file": Path(args.rig).name, "arm_mode": args.arm_mode,
                 "input": str(args.keypoints or args.text)}
    frames: dict[str, set[tuple[str, int]]] = {}
    for layer in ("source", "rig"):
        rows = [s for s in spans if s.layer == layer and s.rule == "joint_angle"
                and "wrist" in s.detail]
        frames[layer] = {(s.detail, t) for s in rows for t in range(s.start, s.end + 1)}
        for s in rows:
            print(f"{layer:6s} {s.detail:24s} frames {s.start:4d}-{s.end:4d} peak {s.peak:6.1f} deg")
        out[layer] = {"spans": len(rows), "frames": len(frames[layer]),
                      "worst_peak_deg": round(max((s.peak for s in rows), default=0.0), 2)}
    only = frames["rig"] - frames["source"]
    out["rig_only_frames"] = len(only)
    out["rig_only_worst_peak_deg"] = round(max(
        (s.peak for s in spans if s.layer == "rig" and s.rule == "joint_angle" and "wrist" in s.detail
         and any((s.detail, t) in only for t in range(s.start, s.end + 1))), default=0.0), 2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
