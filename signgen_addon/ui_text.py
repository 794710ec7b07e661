"""Text that fits the sidebar: measure with Blender's UI font and wrap long lines into rows.

Blender cuts a label that is wider than its column ("Last take: SignGe...orhersag"); the panel
instead splits long text into several rows at the region's real width (`context.region.width`)
and keeps labels short. Widths are measured with `blf` at the UI font size (11 pt x UI scale);
where `blf` cannot measure, an average glyph width stands in.
"""
from __future__ import annotations

from typing import Any, Callable

UI_POINTS = 11.0       # Blender's UI_DEFAULT_TEXT_POINTS
AVERAGE_GLYPH = 6.0    # px at UI scale 1 (measured: 415 px for a 74-character status line)
ICON_PX = 20.0         # one icon column (UI_UNIT_X at UI scale 1)
PAD_PX = 8.0           # text margins of a label
# Panel chrome between the sidebar's width and a label row: the category tabs (~26 px), the
# panel's outer gaps and inner spacing (~2 x 13 px); a UIList row loses its box and scrollbar too.
PANEL_CHROME_PX = 52.0
LIST_CHROME_PX = 23.0
DEFAULT_SIDEBAR_PX = 220.0  # UI_SIDEBAR_PANEL_WIDTH in Blender 4.x (280 in later versions)


def ui_scale(context: Any = None) -> float:
    try:
        import bpy
        return float((context or bpy.context).preferences.view.ui_scale)
    except Exception:  # noqa: BLE001 - no preferences (tests, background): scale 1
        return 1.0


def text_width(text: str, scale: float = 1.0) -> float:
    """Width in px of `text` in the UI font at `scale` (1 = 100 %)."""
    try:
        import blf
        blf.size(0, UI_POINTS * scale)
        return float(blf.dimensions(0, text)[0])
    except Exception:  # noqa: BLE001 - no font module: estimate
        return len(text) * AVERAGE_GLYPH * scale


def label_width(text: str, icon: bool = False, scale: float = 1.0) -> float:
    """What a label with `text` (and an icon) needs not to be cut."""
    return text_width(text, scale) + (PAD_PX + (ICON_PX if icon else 0.0)) * scale


def panel_text_px(region_width: float | None, scale: float = 1.0) -> float:
    """Room for a label row in a sidebar panel of a region `region_width` px wide."""
    width = region_width if region_width and region_width > 1 else DEFAULT_SIDEBAR_PX * scale
    return max(width - PANEL_CHROME_PX * scale, 40.0 * scale)


def wrap(text: str, width_px: float, measure: Callable[[str], float] = text_width) -> list[str]:
    """Greedy word wrap of `text` into lines at most `width_px` wide (a word wider than a line
    is cut into pieces that fit)."""
    lines: list[str] = []
    current = ""
    for word in text.split():
        candidate = f"{current} {word}" if current else word
        if measure(candidate) <= width_px:
            current = candidate
            continue
        if current:
            lines.append(current)
        while measure(word) > width_px and len(word) > 1:
            cut = len(word) - 1
            while cut > 1 and measure(word[:cut]) > width_px:
                cut -= 1
            lines.append(word[:cut])
            word = word[cut:]
        current = word
    if current:
        lines.append(current)
    return lines or [""]


def wrapped_label(layout: Any, context: Any, text: str, icon: str = 'NONE',
                  inset: float = 0.0) -> list[str]:
    """Draw `text` as as many label rows as the sidebar needs (the icon on the first row, the
    others indented under it); `inset`: px the layout is narrower than the panel (a box).
    Returns the lines drawn."""
    scale = ui_scale(context)
    region = getattr(context, "region", None)
    room = panel_text_px(getattr(region, "width", None), scale) - (PAD_PX + inset) * scale
    if icon != 'NONE':
        room -= ICON_PX * scale
    lines = wrap(text, room, lambda t: text_width(t, scale))
    col = layout.column(align=True)
    for k, line in enumerate(lines):
        col.label(text=line, icon=icon if k == 0 else ('BLANK1' if icon != 'NONE' else 'NONE'))
    return lines
