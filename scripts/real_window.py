"""The extension in a real Blender WINDOW (not -b): Debian 13's Blender 4.3.2 from
scripts/real_blender.sh, on an Xvfb screen, factory settings, the extension zip installed with
`blender --command extension install-file` into a fresh user folder and enabled.

    .venv/bin/python scripts/real_window.py OUT_DIR [--sentence TEXT]

Route (each wait bounded; Blender and Xvfb are killed on any failure):
  1. Xvfb (from the same Debian 13 root, as are `import` and xdotool) on a free display (-displayfd), 1600x900x24, software GL (llvmpipe);
  2. Blender with --window-geometry 0 0 1600 900 and a --python script whose bpy.app.timers
     callback, once the window is drawn, writes `stage_up.json`;
  3. here: the first-run splash is dismissed with xdotool (Escape), the window captured with
     ImageMagick `import -window root` (bpy.ops.screen.screenshot gives black images under
     Xvfb) into before.png; then `go` is written;
  4. the timer adds the default character, signs the sentence, opens the 3D viewport sidebar on
     the SignGen tab, selects the first violations-list row (jumps to its frame, selects its
     bone), redraws and writes `stage_ready.json` (the regions' pixel boxes, the take);
  5. here: after.png is captured, `quit` written, Blender waited for (killed after a timeout).
Returns a dict: paths of the two PNGs, the JSON of both stages, Blender's log and timings.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
SENTENCE = "und nun die wettervorhersage für morgen. #Anna"
SCREEN = (1600, 900)


class WindowError(RuntimeError):
    """The window route failed; the message holds the stage and Blender's log tail."""


# Runs inside Blender. Files in argv after "--": the stage folder and the sentence.
_SCRIPT = textwrap.dedent(r'''
    import json, os, sys, time, traceback
    import bpy

    stage_dir, sentence, lexicon_dirs = sys.argv[sys.argv.index("--") + 1:][:3]
    state = {"phase": "up", "t0": time.time()}

    def write(name, data):
        tmp = os.path.join(stage_dir, name + ".tmp")
        with open(tmp, "w") as f:
            json.dump(data, f)
        os.replace(tmp, os.path.join(stage_dir, name))

    def view3d():
        win = bpy.context.window_manager.windows[0]
        area = max((a for a in win.screen.areas if a.type == 'VIEW_3D'),
                   key=lambda a: a.width * a.height)
        return win, area

    def boxes(win, area):
        """Pixel boxes (left, top, width, height; image rows from the top) of the viewport's
        main and sidebar regions."""
        out = {"window": [win.width, win.height]}
        for region in area.regions:
            if region.type in ('WINDOW', 'UI'):
                out[region.type] = [region.x, win.height - region.y - region.height,
                                    region.width, region.height]
        return out

    def sign():
        win, area = view3d()
        window_region = next(r for r in area.regions if r.type == 'WINDOW')
        out = {"errors": []}
        with bpy.context.temp_override(window=win, screen=win.screen, area=area,
                                       region=window_region):
            cube = bpy.data.objects.get("Cube")
            if cube is not None:  # the factory cube would hide the character
                bpy.data.objects.remove(cube)
            out["add"] = sorted(bpy.ops.signgen.add_default_character())
            settings = bpy.context.scene.signgen
            settings.text = sentence
            out["sign_language"] = settings.sign_language
            out["sign"] = sorted(bpy.ops.signgen.sign())
            out["take"] = settings.last_action
            out["kvr"] = settings.last_kvr
            out["violations"] = len(settings.violations)
            # Frame the character in the viewport, then open the sidebar (its SignGen tab is
            # picked from outside with Ctrl+Wheel: Region.active_panel_category is read-only).
            bpy.ops.view3d.view_selected()
            area.spaces.active.show_region_ui = True
            if len(settings.violations):
                settings.violation_index = 0  # the row's click: jump to its frame + bone
                row = settings.violations[0]
                out["row"] = [row.rule, row.bone, row.frame_start, row.frame_end]
            out["frame"] = bpy.context.scene.frame_current
            for region in area.regions:
                region.tag_redraw()
        return win, area, out

    def tick():
        try:
            if state["phase"] == "up":
                win, area = view3d()
                write("stage_up.json", {"version": bpy.app.version_string,
                                        "seconds": time.time() - state["t0"],
                                        **boxes(win, area)})
                state["phase"] = "wait_go"
            elif state["phase"] == "wait_go":
                if os.path.exists(os.path.join(stage_dir, "go")):
                    t = time.time()
                    win, area, out = sign()
                    out["sign_seconds"] = time.time() - t
                    state["out"], state["phase"], state["draws"] = out, "drawing", 0
            elif state["phase"] == "drawing":
                # a few event-loop turns so the sidebar, its list and the overlay are drawn
                state["draws"] += 1
                win, area = view3d()
                for region in area.regions:
                    region.tag_redraw()
                if state["draws"] >= 4:
                    write("stage_ready.json", {**state["out"], **boxes(win, area)})
                    state["phase"] = "wait_quit"
            elif state["phase"] == "wait_quit":
                win, area = view3d()
                ui = next(r for r in area.regions if r.type == 'UI')
                write("category.json", {"category": ui.active_panel_category})
                if os.path.exists(os.path.join(stage_dir, "quit")):
                    bpy.ops.wm.quit_blender()
                    return None
        except Exception:
            write("stage_error.json", {"phase": state["phase"],
                                       "error": traceback.format_exc()})
            return None
        return 0.5

    # The extension installed by the command line; factory settings do not enable it.
    bpy.ops.preferences.addon_enable(module="bl_ext.user_default.signgen")
    # The shared fingerspelling/lexicon folders, named in the add-on preferences as a user
    # would (the installed copy cannot find ../shared next to the repository).
    prefs = bpy.context.preferences.addons["bl_ext.user_default.signgen"].preferences
    prefs.lexicon_dirs = lexicon_dirs
    bpy.app.timers.register(tick, first_interval=2.0)
''')


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def real_blender() -> Path:
    """The wrapper printed by scripts/real_blender.sh (set up on first use)."""
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "real_blender.sh")],
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise WindowError(f"scripts/real_blender.sh exit {proc.returncode}: {proc.stderr[-3000:]}")
    return Path(proc.stdout.strip().splitlines()[-1])


def _start_xvfb(run: list[str], env: dict) -> tuple[subprocess.Popen, str]:
    read, write = os.pipe()
    xvfb = subprocess.Popen([*run, "Xvfb", "-displayfd", str(write), "-screen", "0",
                             f"{SCREEN[0]}x{SCREEN[1]}x24", "-nolisten", "tcp"],
                            pass_fds=(write,), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    os.close(write)
    number, deadline = b"", time.time() + 30
    while not number.endswith(b"\n") and time.time() < deadline:
        chunk = os.read(read, 16)
        if not chunk:
            break
        number += chunk
    os.close(read)
    if not number.strip():
        _kill(xvfb)
        raise WindowError("Xvfb did not report a display within 30 s")
    return xvfb, f":{number.decode().strip()}"


def _kill(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)


def _pick_tab(run: list[str], display: str, env: dict, stage: Path, ready: dict,
              deadline: float, tab: str = "SignGen") -> str:
    """Clicks down the sidebar's tab strip (its right edge: Item, Tool, View, SignGen, ...)
    until Blender's script reports `tab` as the region's active category; returns the last
    category seen. (Region.active_panel_category is read-only in 4.3, and Ctrl+Wheel over the
    sidebar would change the number field under the pointer.)"""
    left, top, width, height = ready["UI"]
    x, seen = left + width - 10, ""
    for y in range(top + 10, top + min(height, 400), 15):
        path = stage / "category.json"
        path.unlink(missing_ok=True)
        subprocess.run([*run, "env", f"DISPLAY={display}", "xdotool", "mousemove", str(x),
                        str(y), "click", "1"], env=env, timeout=30, capture_output=True)
        t = time.time()
        while not path.exists() and time.time() < min(t + 10, deadline):
            time.sleep(0.2)
        seen = json.loads(path.read_text())["category"] if path.exists() else ""
        if seen == tab or time.time() > deadline:
            break
    # Scroll the sidebar down (plain wheel scrolls the region) so the Violations list shows.
    subprocess.run([*run, "env", f"DISPLAY={display}", "xdotool", "mousemove",
                    str(left + width // 2), str(top + height // 2),
                    "click", "--repeat", "12", "--delay", "100", "5"],
                   env=env, timeout=30, capture_output=True)
    time.sleep(1.0)
    # the pointer away from the sidebar, so no hover highlight lands in the picture
    subprocess.run([*run, "env", f"DISPLAY={display}", "xdotool", "mousemove", "200", "600"],
                   env=env, timeout=30, capture_output=True)
    return seen


def _tail(log: Path, n: int = 4000) -> str:
    return log.read_text(errors="replace")[-n:] if log.exists() else "(no log)"


def capture(out_dir: Path, sentence: str = SENTENCE, *, blender: Path | None = None,
            timeout: float = 600.0) -> dict:
    """Run the route of the module docstring; PNGs and logs go to `out_dir`."""
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    blender = blender or real_blender()
    t_start = time.time()
    builder = _load(ROOT / "scripts" / "build_extension.py", "build_extension_window")
    # No bundled wheels: the root's own onnxruntime/pose-format serve (the wheels zip is
    # tested by tests/test_real_blender.py).
    (zip_path,) = builder.build(out_dir / "dist", build_dir=out_dir / "build")
    user, stage = out_dir / "user", out_dir / "stage"
    shutil.rmtree(user, ignore_errors=True)
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user),
               SIGNGEN_BIND=f"{ROOT}:{SHARED}:{out_dir}")
    # Xvfb, ImageMagick and xdotool from the same Debian 13 root (real_blender.sh installs
    # them there); its /tmp, so the X socket in /tmp/.X11-unix, is the host's.
    run = [str(blender.parent / "trixie-run")]
    env.pop("PYTHONPATH", None)
    install = subprocess.run([str(blender), "--command", "extension", "install-file", "-r",
                              "user_default", "-e", str(zip_path)], cwd=out_dir, env=env,
                             capture_output=True, text=True, timeout=300)
    if install.returncode != 0 or "Installed" not in install.stdout + install.stderr:
        raise WindowError(f"install-file failed: {(install.stdout + install.stderr)[-3000:]}")
    script = out_dir / "window_script.py"
    script.write_text(_SCRIPT, encoding="utf-8")
    log = out_dir / "blender.log"
    xvfb = proc = None
    result: dict = {"zip": str(zip_path)}
    try:
        xvfb, display = _start_xvfb(run, env)
        env["DISPLAY"] = display
        with open(log, "w") as log_file:
            proc = subprocess.Popen(
                [str(blender), "--factory-startup", "--window-geometry", "0", "0",
                 str(SCREEN[0]), str(SCREEN[1]), "--python", str(script), "--",
                 str(stage), sentence, ";".join(str(SHARED / "data" / d) for d in
                                                ("fingerspelling", "lexicon_sgg"))],
                cwd=out_dir, env=env, stdout=log_file, stderr=subprocess.STDOUT,
                start_new_session=True)
        deadline = time.time() + timeout

        def wait_for(name: str) -> dict:
            while time.time() < deadline:
                if (stage / "stage_error.json").exists():
                    raise WindowError(f"Blender's script failed: "
                                      f"{(stage / 'stage_error.json').read_text()}")
                if (stage / name).exists():
                    return json.loads((stage / name).read_text())
                if proc.poll() is not None:
                    raise WindowError(f"Blender exited ({proc.returncode}) before {name}")
                time.sleep(0.5)
            raise WindowError(f"no {name} within {timeout:.0f} s")

        def shoot(name: str) -> Path:
            png = out_dir / name
            subprocess.run([*run, "import", "-window", "root", "-display", display, str(png)],
                           check=True, timeout=120, capture_output=True, env=env)
            return png

        result["up"] = wait_for("stage_up.json")
        result["seconds_to_window"] = time.time() - t_start
        time.sleep(2.0)  # the splash is drawn by the first redraws
        result["splash"] = shoot("splash.png")
        # The factory first-run splash: Escape closes it (the pointer must be over the window).
        subprocess.run([*run, "env", f"DISPLAY={display}", "xdotool", "mousemove", "800", "450", "key", "Escape"],
                       env=env, timeout=30, capture_output=True)
        time.sleep(2.0)
        result["before"] = shoot("before.png")
        (stage / "go").write_text("go")
        result["ready"] = wait_for("stage_ready.json")
        result["category"] = _pick_tab(run, display, env, stage, result["ready"], deadline)
        time.sleep(2.0)
        result["after"] = shoot("after.png")
        (stage / "quit").write_text("quit")
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            _kill(proc)
        result["returncode"] = proc.returncode
        result["seconds"] = time.time() - t_start
    except (WindowError, subprocess.SubprocessError, OSError) as exc:
        _kill(proc)
        raise WindowError(f"{exc}\n--- Blender log tail ---\n{_tail(log)}") from exc
    finally:
        _kill(proc)
        _kill(xvfb)
    result["log"] = log.read_text(errors="replace")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--sentence", default=SENTENCE)
    args = parser.parse_args(argv)
    try:
        result = capture(args.out_dir, args.sentence)
    except WindowError as exc:
        print(f"real_window: ERROR: {exc}", file=sys.stderr)
        return 1
    summary = {k: (str(v) if isinstance(v, Path) else v) for k, v in result.items() if k != "log"}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
