"""Render a few frames of a signed take on the default character and join them into one strip
(the README's preview picture): the batch preview camera (app.blender.framing) over the take,
Workbench, KALS violations as red spheres on the violating bones.

    .venv/bin/python scripts/preview_strip.py --out docs/img/preview_strip.png
    blender -b --factory-startup --python scripts/preview_strip.py -- --frames 6 --size 200

Prints one JSON line: the frames, the strip's size in pixels and bytes, and the take's rows.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SENTENCE = "und nun die wettervorhersage für morgen. #Anna"


def parse(argv: list[str]) -> argparse.Namespace:
    argv = argv[argv.index("--") + 1:] if "--" in argv else argv[1:]
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--text", default=SENTENCE, help="sentence to sign (DGS, German text)")
    p.add_argument("--frames", type=int, default=6, help="how many frames the strip shows")
    p.add_argument("--size", type=int, default=200, help="height of one frame in pixels")
    p.add_argument("--out", default=str(ROOT / "docs" / "img" / "preview_strip.png"))
    args = p.parse_args(argv)
    if not 1 <= args.frames <= 16 or not 32 <= args.size <= 1024:
        p.error("--frames must be 1-16 and --size 32-1024")
    return args


def join_strip(paths: list[str], out: str, gap: int = 4) -> tuple[int, int]:
    """Put the PNGs side by side (grey gaps) and save `out` as an 8-bit RGB PNG."""
    import bpy
    import numpy as np
    tiles = []
    for path in paths:
        image = bpy.data.images.load(path)
        w, h = image.size
        tiles.append(np.array(image.pixels[:], dtype=np.float32).reshape(h, w, 4))
        bpy.data.images.remove(image)
    h = tiles[0].shape[0]
    grey = np.full((h, gap, 4), (0.35, 0.35, 0.35, 1.0), dtype=np.float32)
    parts = []
    for k, tile in enumerate(tiles):
        parts += [grey, tile] if k else [tile]
    strip = np.concatenate(parts, axis=1)
    height, width = strip.shape[:2]
    image = bpy.data.images.new("SignGen strip", width, height, alpha=False)
    image.pixels.foreach_set(strip.ravel())
    scene = bpy.context.scene
    settings = scene.render.image_settings
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = 'IMAGE'
    settings.file_format, settings.color_mode, settings.color_depth = 'PNG', 'RGB', '8'
    settings.compression = 100
    tmp = str(Path(out).with_name("." + Path(out).name + ".tmp.png"))
    image.save_render(tmp, scene=scene)
    os.replace(tmp, out)
    bpy.data.images.remove(image)
    return width, height


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv if argv is None else argv)
    sys.path.insert(0, str(ROOT))
    import signgen_bootstrap
    signgen_bootstrap.load_package()  # a take needs no registration (app/ is UI-free)
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    from signgen.app import keypoints
    from signgen.app import take as pipeline
    from signgen.app.blender import render
    from signgen.app.blender.default_character import build_default_character
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    rig = build_default_character(bpy.context)
    seq, _words = keypoints.generate_keypoints(args.text)
    take = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        highlight_spheres=True))
    span = take.frame_end - take.frame_start
    frames = sorted({take.frame_start + round(span * (k + 0.5) / args.frames)
                     for k in range(args.frames)})
    render.setup_render(scene, "workbench", (round(args.size * 3 / 4), args.size))  # portrait
    render.frame_upper_body(scene, rig, take.match.bone_map,
                            list(range(take.frame_start, take.frame_end + 1, 4)))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="signgen_strip_") as folder:
        written = render.render_frames(scene, frames, folder)
        width, height = join_strip(written, args.out)
    print(json.dumps({"out": args.out, "frames": frames, "width": width, "height": height,
                      "bytes": os.path.getsize(args.out), "kals_rows": len(take.violations),
                      "kals_spans": len(take.spans)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
