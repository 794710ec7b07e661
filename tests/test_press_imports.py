"""The first Sign press imports nothing heavy: no scipy (scipy.signal pulled in scipy.stats,
seconds, for one Savitzky-Golay filter), no torch (the bundled model runs on onnxruntime).
Run in a fresh interpreter, since this test session has imported both already."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("bpy")
pytestmark = pytest.mark.bpy

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = r'''
import json, sys
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=sys.argv[2])
rig = max((o for o in bpy.data.objects if o.type == "ARMATURE"), key=lambda o: len(o.data.bones))
before = set(sys.modules)
sys.path.insert(0, sys.argv[1])
import signgen_bootstrap
signgen_bootstrap.load_package().register()
settings = bpy.context.scene.signgen
settings.text, settings.target_rig = "im nordwesten bleibt es heute nacht meist trocken", rig
result = bpy.ops.signgen.sign()
new = sorted({m.split(".")[0] for m in set(sys.modules) - before})
print(json.dumps({"result": sorted(result), "new": new}))
'''


def test_first_press_imports_no_scipy_or_torch(shared_rigs):
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT),
                           str(shared_rigs / "mpfb_game_engine.glb")],
                          capture_output=True, text=True, timeout=600)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert proc.returncode == 0 and line, proc.stderr[-2000:]
    out = json.loads(line[-1])
    assert out["result"] == ["FINISHED"]
    assert "onnxruntime" in out["new"]          # the model really ran in this process
    for heavy in ("scipy", "torch", "matplotlib", "transformers"):
        assert heavy not in out["new"], heavy
