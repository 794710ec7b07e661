"""scripts/preview_strip.py: a strip of preview frames of a signed take, small enough for the
README, with the character in every tile (pixels that differ from the flat background)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.bpy
ROOT = Path(__file__).resolve().parents[1]


def test_strip_shows_the_character_in_every_frame(tmp_path):
    out = tmp_path / "strip.png"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "preview_strip.py"),
                           "--frames", "3", "--size", "96", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    tile_w = round(96 * 3 / 4)
    assert (info["width"], info["height"]) == (3 * tile_w + 2 * 4, 96)
    assert len(info["frames"]) == 3 and info["bytes"] == out.stat().st_size < 300_000
    image = bpy.data.images.load(str(out))
    try:
        w, h = image.size
        rgb = np.array(image.pixels[:], dtype=np.float32).reshape(h, w, 4)[..., :3]
    finally:
        bpy.data.images.remove(image)
    background = rgb[h - 1, 0]  # a top corner: the world colour
    for k in range(3):
        tile = rgb[:, k * (tile_w + 4):k * (tile_w + 4) + tile_w]
        body = np.abs(tile - background).max(axis=-1) > 0.1
        assert 0.10 < body.mean() < 0.70, (k, body.mean())  # a body, neither a dot nor all
