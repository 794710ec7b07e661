"""The extension in a real Blender WINDOW: Debian 13's Blender 4.3.2 (scripts/real_blender.sh) on
an Xvfb screen, factory settings, the zip installed with `blender --command extension
install-file` and enabled; Blender's own timer adds the default character, signs one sentence,
opens the SignGen sidebar tab and selects the first violations-list row (scripts/real_window.py
drives it). The window is captured with ImageMagick `import -window root` before and after
signing, and the pictures are checked: not blank, the red KALS highlight drawn in the viewport,
the sidebar showing the SignGen tab with the selected row. The PNGs are kept in out/window/.

Fails (with Blender's log tail) when the real Blender or the window cannot be set up; nothing
here is skipped.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from file_modules import load_script

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.real_blender, pytest.mark.slow]


def _window_module():
    return load_script("real_window.py", "real_window")


def _pixels(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _box(image: np.ndarray, box: list[int]) -> np.ndarray:
    left, top, width, height = box
    return image[top:top + height, left:left + width]


def _highlight_red(region: np.ndarray) -> int:
    """Pixels of the KALS red (overlay (1, 0.1, 0.1) and the red bone colour: G ~ B, both low);
    the theme's red X axis line has B well above G, so it does not count."""
    r, g, b = region[..., 0], region[..., 1], region[..., 2]
    return int(((r > 230) & (g < 50) & (b < 50) & (np.abs(g - b) < 8)).sum())


def _selected_row(region: np.ndarray) -> int:
    """Pixels of the default theme's selected list row (71, 114, 179)."""
    return int((np.abs(region - np.array([71, 114, 179])).max(axis=-1) < 12).sum())


@pytest.fixture(scope="module")
def window(tmp_path_factory):
    module = _window_module()
    tmp = tmp_path_factory.mktemp("real_window")
    try:
        result = module.capture(tmp, timeout=600)
    except module.WindowError as exc:
        pytest.fail(f"the real Blender window route failed: {exc}", pytrace=False)
    keep = ROOT / "out" / "window"
    keep.mkdir(parents=True, exist_ok=True)
    for name in ("splash", "before", "after"):
        shutil.copy2(result[name], keep / f"{name}.png")
    shutil.copy2(tmp / "blender.log", keep / "blender.log")
    return result


def test_blender_signed_in_the_window(window):
    up, ready = window["up"], window["ready"]
    assert up["version"].startswith("4.3") and up["window"] == [1600, 900], up
    assert window["returncode"] == 0, window["log"][-3000:]
    assert ready["add"] == ["FINISHED"] and ready["sign"] == ["FINISHED"], ready
    assert ready["take"].startswith("SignGen") and ready["violations"] > 0, ready
    # selecting the first row jumped to its first frame
    assert ready["frame"] == ready["row"][2], ready
    assert "Traceback" not in window["log"], window["log"][-3000:]


def test_capture_is_the_real_window_not_black(window):
    after = _pixels(window["after"])
    assert after.shape == (900, 1600, 3)
    # measured: mean 60, std 26 (Blender's dark grey theme); black or blank would be ~0
    assert after.mean() > 30 and after.std() > 15, (after.mean(), after.std())
    # the splash is gone from `before` (its picture differs from the splash capture there)
    splash, before = _pixels(window["splash"]), _pixels(window["before"])
    centre = (slice(250, 650), slice(550, 1050))
    assert np.abs(splash[centre] - before[centre]).mean() > 10


def test_viewport_draws_the_red_highlight(window):
    ready = window["ready"]
    before = _highlight_red(_box(_pixels(window["before"]), ready["WINDOW"]))
    after = _highlight_red(_box(_pixels(window["after"]), ready["WINDOW"]))
    # measured: 9-12 before (anti-aliased axis pixels), after: 148-177 with the previous model,
    # 57 with the retrained one, 36 once the solver keeps the rig's wrists inside the limits,
    # 29 once the forearm's twist no longer flips (issue 9: fewer violating bones on this
    # sentence each time); the highlight is what is tested, not how many bones break a rule:
    # at least 12 red pixels more than before (4x the 3-pixel spread of `before`)
    assert before < 20 and after - before >= 12, (before, after)


def test_sidebar_shows_signgen_with_the_selected_violation(window):
    ready = window["ready"]
    assert window["category"] == "SignGen", window["category"]
    left, top, width, height = ready["UI"]
    assert width > 200 and height > 400, ready["UI"]  # the sidebar is open
    before = _box(_pixels(window["before"]), ready["UI"])
    after = _box(_pixels(window["after"]), ready["UI"])
    # measured: std 34 with the panel vs 10 for the bare viewport there; mean change 24
    assert after.std() > 20 and np.abs(after - before).mean() > 10
    # the active violations-list row, drawn in the theme's selection blue (measured 3340 px)
    assert _selected_row(before) < 100 and _selected_row(after) > 1000, (
        _selected_row(before), _selected_row(after))
