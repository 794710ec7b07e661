"""End to end on real data: a PHOENIX14T sequence retargeted by rigs.solver onto the MPFB rig,
baked by app.blender.bake, checked by core.kals and highlighted; then a second take on top."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core import kals, roles  # noqa: E402
from signgen.core.io.skels import read_skels  # noqa: E402
from signgen.app.blender import actions as act  # noqa: E402
from signgen.app.blender import bake  # noqa: E402
from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.rigs.presets import detect_preset  # noqa: E402
from signgen.app.blender import highlight as hl  # noqa: E402

from signgen.rigs import solver  # noqa: E402


@pytest.fixture
def mpfb(shared_rigs: Path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    yield next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_solver_result_bakes_evaluates_and_highlights(mpfb, shared_data, tmp_path):
    seqs = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")
    seq = seqs[0]
    detection = detect_preset(rig_from_armature(mpfb))
    assert detection.preset is not None
    result = solver.retarget(seq, rig_from_armature(mpfb), detection.mapped,
                             bone_properties=detection.preset.set_properties)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    action = bake.bake_result(mpfb, result, action_name=f"SignGen: {seq.text[:20]}")
    assert action.frame_range[1] == seq.num_frames

    # The evaluated pose reproduces the solver's local rotations on every baked bone.
    for t in (0, seq.num_frames // 2, seq.num_frames - 1):
        scene.frame_set(1 + t)
        for bone, quats in result.rotations.items():
            pb = mpfb.pose.bones[bone]
            if pb.rotation_mode == "QUATERNION":
                got = np.array(pb.rotation_quaternion)
            else:
                got = np.array(pb.matrix_basis.to_quaternion())
            assert abs(abs(float(np.dot(got, quats[t]))) - 1.0) < 1e-4, (bone, t)

    # KALS on the source, highlighted on the rig, with a JSON report; then cleared.
    check = kals.check(seq.joints, seq.mask)
    report = hl.apply_highlights(mpfb, check, roles.bone_for_joint(detection.mapped),
                                 report_path=tmp_path / "report.json")
    assert report["action"] == action.name and report["num_spans"] == len(check.spans)
    assert json.loads((tmp_path / "report.json").read_text())["num_spans"] == len(check.spans)

    # A second take of another sentence: both takes exist, the first on a kept NLA track,
    # and its highlight curves are taken off when the new take is highlighted.
    second = bake.bake_result(mpfb, solver.retarget(seqs[1], rig_from_armature(mpfb),
                                                    detection.mapped),
                              action_name=f"SignGen: {seqs[1].text[:20]}")
    assert second.name != action.name and bpy.data.actions.get(action.name) is action
    assert [t.strips[0].action for t in bake.signgen_tracks(mpfb)] == [action]
    hl.apply_highlights(mpfb, kals.check(seqs[1].joints, seqs[1].mask),
                        roles.bone_for_joint(detection.mapped))
    assert not [c for c in act.action_fcurves(action) if "signgen_kals" in c.data_path
                or ".color." in c.data_path]
    assert [c for c in act.action_fcurves(second) if "signgen_kals" in c.data_path]
    hl.clear_highlights(mpfb)
    assert not [c for c in act.action_fcurves(second) if "signgen_kals" in c.data_path]
