"""The arm mode (RetargetOptions.arm_mode) from the panel's Arm Placement and the batch's
--arm-mode to the baked take, on the real MPFB game-engine rig."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.app import take as pipeline  # noqa: E402
from signgen.app.errors import SignGenError  # noqa: E402
from signgen.core.io import load_keypoints  # noqa: E402
from signgen.operators.common import take_options  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FRAMES = (5, 15, 25, 35)


def _wrists(rig: bpy.types.Object, start: int) -> np.ndarray:
    """(F, 2, 3) world heads of both hand bones at FRAMES of the baked take."""
    scene = bpy.context.scene
    out = []
    for f in FRAMES:
        scene.frame_set(start + f)
        out.append([np.array(rig.matrix_world @ rig.pose.bones[b].head) for b in ("hand_l", "hand_r")])
    return np.array(out)


def test_arm_mode_setting_changes_the_baked_wrist(addon, shared_rigs, shared_data):
    """The panel's setting reaches the solver: PLACE puts the wrists where the signer's are
    (in the rig's proportions), DIRECTION copies bone directions and lands them elsewhere
    (docs: 0.11-0.24 shoulder widths median on the MPFB rigs; here PHOENIX dev 1, measured
    0.17 sw median between the two takes)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    rig = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    settings = bpy.context.scene.signgen
    settings.target_rig = rig
    assert settings.arm_mode == 'PLACE'                      # the default
    seq = load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[1].slice_frames(0, 40)
    width = np.linalg.norm(rig.matrix_world @ rig.pose.bones["upperarm_l"].head
                           - rig.matrix_world @ rig.pose.bones["upperarm_r"].head)
    wrists, actions = {}, {}
    for mode in ('PLACE', 'DIRECTION', 'PLACE'):
        settings.arm_mode = mode
        options = take_options(bpy.context)
        assert options.arm_mode == mode
        take = pipeline.retarget_and_bake(bpy.context, rig, seq, options)
        key = mode if mode not in wrists else "PLACE again"
        wrists[key], actions[key] = _wrists(rig, take.frame_start), take.action.name
    apart = np.linalg.norm(wrists["PLACE"] - wrists["DIRECTION"], axis=-1) / width
    assert np.median(apart) > 0.1, apart
    # the same setting gives the same take (the difference is the mode, not the run)
    assert np.abs(wrists["PLACE"] - wrists["PLACE again"]).max() < 1e-4 * width
    assert len(set(actions.values())) == 3
    with pytest.raises(SignGenError, match="arm mode"):
        pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(arm_mode="BOGUS"))


def _bvh_motion(path: Path) -> np.ndarray:
    """(frames, channels) of a BVH file's MOTION block."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    return np.array([[float(x) for x in line.split()] for line in lines[start:] if line.strip()])


@pytest.mark.slow
def test_batch_arm_mode_flag(shared_rigs, shared_data, tmp_path):
    """--arm-mode reaches the take (the exported BVH differs) and the summary records it;
    a bad value is refused by the argument parser (exit 2)."""
    clip = shared_data / "asl_signs_mediapipe" / "signs" / "house.json"
    motion, items = {}, {}
    for mode in ("place", "direction"):
        out = tmp_path / mode
        args = [sys.executable, str(ROOT / "scripts" / "signgen_batch.py"), "--keypoints",
                str(clip), "--rig", str(shared_rigs / "mpfb_game_engine.glb"), "--export", "bvh",
                "--no-blend", "--out", str(out)]
        if mode != "place":               # place is the default
            args += ["--arm-mode", mode]
        proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        items[mode] = json.loads((out / "summary.json").read_text())["items"][0]
        motion[mode] = _bvh_motion(next(out.glob("*.bvh")))
    assert items["place"]["arm_mode"] == "place" and items["direction"]["arm_mode"] == "direction"
    assert motion["place"].shape == motion["direction"].shape
    # rotation channels (degrees) of the arms differ by tens of degrees (measured 32)
    assert np.abs(motion["place"] - motion["direction"]).max() > 10.0
    bad = subprocess.run([sys.executable, str(ROOT / "scripts" / "signgen_batch.py"), "--text",
                          "x", "--arm-mode", "sideways", "--out", str(tmp_path / "bad")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--arm-mode" in bad.stderr
