"""Load the generator and the lexicons once, off the UI thread, before the first Sign press.

`start(checkpoint, backend, lexicon_dirs)` runs `warm_up` in a daemon thread: it imports the
press path's pure modules, creates the onnxruntime session (`keypoints.get_generator`), reads
the lexicon indexes and signs one short sentence (first-run allocations), touching no bpy data.
Every press calls `wait()` first (in `keypoints.generate_keypoints`), so the two never load
the same thing twice; a failure in the warm-up is only remembered (`state["error"]`): the
press then loads and reports as always.
"""
from __future__ import annotations

import threading
import time
from typing import Any

WARMUP_TEXT = "hallo"
_lock = threading.Lock()
_thread: threading.Thread | None = None
state: dict[str, Any] = {"seconds": None, "error": ""}


def warm_up(checkpoint: str = "", backend: str = "auto",
            lexicon_dirs: tuple[str, ...] = ()) -> float:
    """Everything the first press would load, now; returns the seconds it took."""
    t0 = time.perf_counter()
    from ..core import kals  # noqa: F401 - imported for the press
    from ..rigs import presets, solver  # noqa: F401
    from . import keypoints
    presets.load_presets()
    keypoints.generate_keypoints(WARMUP_TEXT, checkpoint=checkpoint, backend=backend,
                                 lexicon_dirs=lexicon_dirs)
    return time.perf_counter() - t0


def _run(*args: Any) -> None:
    try:
        state["seconds"] = warm_up(*args)
    except Exception as exc:  # noqa: BLE001 - the press will load and report it properly
        state["error"] = f"{type(exc).__name__}: {exc}"


def start(checkpoint: str = "", backend: str = "auto", lexicon_dirs: tuple[str, ...] = ()
          ) -> threading.Thread:
    """Start the warm-up thread (once; a running or finished one is returned as it is)."""
    global _thread
    with _lock:
        if _thread is None:
            _thread = threading.Thread(target=_run, args=(checkpoint, backend,
                                                          tuple(lexicon_dirs)),
                                       name="signgen-warmup", daemon=True)
            _thread.start()
        return _thread


def wait(timeout: float | None = None) -> None:
    """Block until a started warm-up is done (no-op when none runs, or from inside it)."""
    thread = _thread
    if thread is not None and thread is not threading.current_thread() and thread.is_alive():
        thread.join(timeout)


def reset() -> None:
    """Forget the warm-up (unregister; tests)."""
    global _thread
    wait()
    with _lock:
        _thread = None
        state.update(seconds=None, error="")
