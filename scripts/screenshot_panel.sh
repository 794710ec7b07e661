#!/usr/bin/env bash
# docs/img/panel.png for the README: the real Blender 4.3.2 window (scripts/real_window.py:
# Xvfb, factory settings, the installed extension, the default character signing one sentence,
# the SignGen sidebar with the first violation selected), cropped to the viewport around the
# character plus the sidebar and scaled to keep the file small (< 400 KB).
#
#   bash scripts/screenshot_panel.sh [OUT_PNG]     # default docs/img/panel.png; needs root
#
# The full captures and Blender's log stay in out/window/panel/ (git-ignored).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out_png="${1:-$repo/docs/img/panel.png}"
python="$repo/.venv/bin/python"
[ -x "$python" ] || python=python3
work="$repo/out/window/panel"
mkdir -p "$work"
"$python" "$repo/scripts/real_window.py" "$work" > "$work/summary.json"
"$python" - "$work" "$out_png" <<'PY'
import json, sys
from pathlib import Path
from PIL import Image
work, out = Path(sys.argv[1]), Path(sys.argv[2])
ready = json.loads((work / "stage" / "stage_ready.json").read_text())
left, top, width, height = ready["UI"]          # the sidebar region, pixels from the top
view = ready["WINDOW"]                            # the viewport's main region
box = (max(view[0], left - 620), view[1], left + width, view[1] + view[3])
image = Image.open(work / "after.png").convert("RGB").crop(box)
image = image.resize((image.width * 3 // 4, image.height * 3 // 4), Image.LANCZOS)
out.parent.mkdir(parents=True, exist_ok=True)
image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
size = out.stat().st_size
print(f"screenshot_panel: {out} {image.width}x{image.height} {size // 1024} KB")
sys.exit(0 if size < 400 * 1024 else f"screenshot_panel: {out} is {size // 1024} KB (> 400)")
PY
