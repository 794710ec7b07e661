"""The warm-up thread loads the model and lexicons once; the press after it loads nothing."""
from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

from signgen.app import keypoints, warmup  # noqa: E402
from signgen.app.errors import SignGenError  # noqa: E402
from signgen.operators import generate as gen_ops  # noqa: E402

pytestmark = pytest.mark.bpy


def test_warmup_thread_then_press_loads_nothing_again(addon, monkeypatch):
    # Background Blender (tests, batch) registers no timer: a batch presses at once.
    assert bpy.app.background and not bpy.app.timers.is_registered(gen_ops._start_warmup)
    keypoints._GENERATORS.clear()
    warmup.reset()
    gen_ops._start_warmup()             # what the timer runs in the UI, one second in
    thread = warmup._thread
    assert thread is not None and thread.name == "signgen-warmup"
    warmup.wait(120)
    assert not thread.is_alive()
    assert warmup.state["error"] == "" and warmup.state["seconds"] > 0
    assert ("", "auto") in keypoints._GENERATORS
    from signgen.model import inference
    loads = []
    monkeypatch.setattr(inference.Generator, "load",
                        classmethod(lambda cls, **kw: loads.append(kw)))
    seq, _words = keypoints.generate_keypoints("im nordwesten bleibt es trocken")
    assert seq.num_frames > 10 and loads == []
    assert warmup.start() is thread      # once per session


def test_a_failing_warmup_is_remembered_and_the_press_reports_it(addon, tmp_path):
    warmup.reset()
    warmup.start(str(tmp_path / "missing.pt"), "auto", ())
    warmup.wait(60)
    assert "Checkpoint not found" in warmup.state["error"]
    with pytest.raises(SignGenError, match="Checkpoint not found"):
        keypoints.generate_keypoints("hallo", checkpoint=str(tmp_path / "missing.pt"))
    warmup.reset()
