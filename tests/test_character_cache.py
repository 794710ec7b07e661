"""The default character generated once and appended afterwards: the appended one is the same
character (bones, rest pose, constraints, drivers, body) and bakes the same take; a new key
(Blender version or generator code) or a damaged cache file rebuilds it."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core import roles  # noqa: E402
from signgen.core.io import load_keypoints  # noqa: E402
from signgen.app import take as pipeline  # noqa: E402
from signgen.app.blender import character_cache as cc  # noqa: E402
from signgen.app.blender import kals_layers  # noqa: E402

pytestmark = pytest.mark.bpy


def _summary(rig):
    bones = {b.name: np.array(b.matrix_local) for b in rig.data.bones}
    constraints = sorted((pb.name, c.type, c.subtarget if hasattr(c, "subtarget") else "")
                         for pb in rig.pose.bones for c in pb.constraints)
    drivers = sorted(d.data_path for d in (rig.animation_data.drivers
                                           if rig.animation_data else ()))
    body = next(o for o in bpy.data.objects if o.parent == rig and o.type == 'MESH')
    return bones, constraints, drivers, len(body.data.vertices), sorted(body.vertex_groups.keys())


def _bake(rig, seq):
    bpy.context.view_layer.objects.active = rig
    take = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(start_frame=1))
    points = roles.joint_points(take.match.bone_map)
    frames = pipeline.take_frames(1, seq.num_frames, pipeline.scene_fps(bpy.context.scene),
                                  seq.fps)
    return kals_layers.evaluate_joints(bpy.context.scene, rig, points, frames)[0], take


def test_cached_character_is_the_generated_one(addon, tmp_path, monkeypatch, shared_data):
    monkeypatch.setenv("SIGNGEN_CACHE_DIR", str(tmp_path))
    seq = load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    built = cc.add_default_character(bpy.context)
    assert cc.LAST_SOURCE["source"] == "built" and cc.cache_path().is_file()
    assert str(tmp_path) in cc.LAST_SOURCE["path"]
    want = _summary(built)
    want_joints, want_take = _bake(built, seq)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    progress = []
    appended = cc.add_default_character(bpy.context, progress=progress.append)
    assert cc.LAST_SOURCE["source"] == "cache" and progress[-1] == 1.0
    assert appended.library is None and appended.name == "SignGen Character"
    assert bpy.context.view_layer.objects.active == appended
    got = _summary(appended)
    assert got[0].keys() == want[0].keys()
    assert max(np.abs(got[0][n] - want[0][n]).max() for n in want[0]) < 1e-6
    assert got[1:] == want[1:]
    joints, take = _bake(appended, seq)
    assert np.abs(joints - want_joints).max() < 1e-6
    assert [s.to_dict() for s in take.spans] == [s.to_dict() for s in want_take.spans]


def test_new_key_or_damaged_file_rebuilds(addon, tmp_path, monkeypatch):
    monkeypatch.setenv("SIGNGEN_CACHE_DIR", str(tmp_path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    cc.add_default_character(bpy.context)
    first = cc.cache_path()
    # The generator code changed: another key, another file, built afresh.
    monkeypatch.setattr(cc, "cache_key", lambda: "0123456789abcdef")
    assert cc.cache_path() != first
    bpy.ops.wm.read_factory_settings(use_empty=True)
    cc.add_default_character(bpy.context)
    assert cc.LAST_SOURCE["source"] == "built" and cc.cache_path().is_file()
    # A damaged file fails its checksum: rebuilt, and the scene holds one character.
    with open(cc.cache_path(), "r+b") as fh:
        fh.seek(2000)
        fh.write(b"\xa5" * 64)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig = cc.add_default_character(bpy.context)
    assert cc.LAST_SOURCE["source"] == "built"
    assert [o.name for o in bpy.data.objects if o.type == 'ARMATURE'] == [rig.name]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    cc.add_default_character(bpy.context)
    assert cc.LAST_SOURCE["source"] == "cache"


def test_cache_key_follows_blender_version_and_code():
    key = cc.cache_key()
    assert len(key) == 16 and key == cc.cache_key()
    assert bpy.app.version_string.split()[0].replace(".", "-")[:3] in cc.cache_path().name
