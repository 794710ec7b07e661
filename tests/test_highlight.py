"""KALS highlights on a real rig from a real PHOENIX14T sequence: markers, keyed 0/1 property,
per-frame bone colours, red sphere markers, the JSON report, and an exact clear."""
from __future__ import annotations

import json
import types
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core import kals  # noqa: E402
from signgen.core.io.skels import read_skels  # noqa: E402
from signgen.app.blender import actions as act  # noqa: E402
from signgen.app.blender import bake  # noqa: E402
from signgen.app.blender import highlight as hl  # noqa: E402

# Primal joint -> MPFB game-engine bone that starts at that joint (test mapping).
FINGER_BONES = {"thumb": ("cmc", "mcp", "ip"), "index": ("mcp", "pip", "dip"),
                "middle": ("mcp", "pip", "dip"), "ring": ("mcp", "pip", "dip"),
                "pinky": ("mcp", "pip", "dip")}


def _bone_for_joint() -> dict[str, str]:
    out = {}
    for side, s in (("left", "l"), ("right", "r")):
        out[f"{side}_shoulder"] = f"upperarm_{s}"
        out[f"{side}_elbow"] = f"lowerarm_{s}"
        out[f"{side}_wrist"] = f"hand_{s}"
        out[f"{side}_hand_wrist"] = f"hand_{s}"
        for finger, points in FINGER_BONES.items():
            for k, point in enumerate(points, start=1):
                out[f"{side}_hand_{finger}_{point}"] = f"{finger}_0{k}_{s}"
    out["neck"] = "neck_01"
    out["nose"] = "head"
    return out


@pytest.fixture(scope="module")
def phoenix(shared_data: Path):
    seq = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[1]  # 111 frames
    result = kals.check(seq.joints, seq.mask)
    assert len(result.spans) > 10, "the real sequence should have some violations to show"
    return seq, result


@pytest.fixture
def rig(shared_rigs: Path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    # Bones with their own looks that the clear must put back.
    obj.pose.bones["hand_l"].color.palette = "THEME03"
    custom = obj.pose.bones["lowerarm_l"].color
    custom.palette = "CUSTOM"
    custom.custom.normal = (0.1, 0.6, 0.2)
    custom.custom.active = (0.9, 0.9, 0.1)
    obj.pose.bones["upperarm_l"]["user_prop"] = 3.5
    bpy.context.scene.timeline_markers.new("user marker", frame=7)
    yield obj
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _take(rig, num_frames: int, scene_fps: float = 25.0, start_frame: int = 1):
    q = np.tile([1.0, 0.0, 0.0, 0.0], (num_frames, 1))
    q[:, 0] = np.cos(np.linspace(0, 0.5, num_frames))
    q[:, 3] = np.sin(np.linspace(0, 0.5, num_frames))
    res = types.SimpleNamespace(rotations={"upperarm_l": q, "hand_l": q.copy()},
                                root_location=None, fps=25.0)
    return bake.bake_result(rig, res, action_name="take", scene_fps=scene_fps,
                            start_frame=start_frame)


def _snapshot(obj) -> dict:
    """Everything highlights could touch, as plain values."""
    anim = obj.animation_data
    curves = []
    if anim is not None and anim.action is not None:
        for c in act.action_fcurves(anim.action):
            frames, values = act.read_keys(c)
            curves.append((c.data_path, c.array_index, c.group.name if c.group else None,
                           frames.tolist(), values.tolist()))
    bones = {}
    for pb in obj.pose.bones:
        bones[pb.name] = (pb.color.palette, tuple(pb.color.custom.normal),
                          tuple(pb.color.custom.select), tuple(pb.color.custom.active),
                          pb.color.custom.show_colored_constraints,
                          {k: pb[k] for k in pb.keys()},
                          obj.data.bones[pb.name].color.palette)
    return {"bones": bones, "curves": sorted(curves),
            "markers": sorted((m.name, m.frame) for m in bpy.context.scene.timeline_markers),
            "objects": sorted(o.name for o in bpy.data.objects),
            "meshes": sorted(m.name for m in bpy.data.meshes),
            "materials": sorted(m.name for m in bpy.data.materials),
            "actions": sorted(a.name for a in bpy.data.actions),
            "collections": sorted(c.name for c in bpy.data.collections),
            "obj_props": sorted(obj.keys()),
            "anim": None if anim is None else (anim.action.name if anim.action else None,
                                               len(anim.nla_tracks))}


def _bone_flags(result, bone_for_joint, bone: str) -> np.ndarray:
    flags = np.zeros(result.joint_flags.shape[0], bool)
    for span in result.spans:
        if bone_for_joint.get(span.joint) == bone:
            flags[span.start:span.end + 1] = True
    return flags


def test_apply_shows_spans_and_clear_restores_exactly(rig, phoenix, tmp_path):
    seq, result = phoenix
    _take(rig, seq.num_frames)
    mapping = _bone_for_joint()
    before = _snapshot(rig)
    report_path = tmp_path / "kals.json"
    report = hl.apply_highlights(rig, result, mapping, spheres=True, report_path=report_path)

    # Markers: one per span, named "KALS <rule> <joint>", at the span's first frame.
    markers = [(m.name, m.frame) for m in bpy.context.scene.timeline_markers
               if m.name.startswith("KALS ")]
    assert sorted(markers) == sorted((f"KALS {s.rule} {s.joint}", 1 + s.start)
                                     for s in result.spans)
    # JSON report: every span, with its bone and scene frames.
    saved = json.loads(report_path.read_text())
    assert saved == json.loads(json.dumps(report))
    assert saved["num_spans"] == len(result.spans) == len(saved["spans"])
    for entry, span in zip(saved["spans"], result.spans):
        assert (entry["rule"], entry["joint"], entry["start"], entry["end"]) == \
            (span.rule, span.joint, span.start, span.end)
        assert entry["bone"] == mapping.get(span.joint)
        assert entry["scene_start"] == 1 + span.start and entry["scene_end"] == 1 + span.end
    assert saved["unmapped_joints"] == sorted({s.joint for s in result.spans
                                               if s.joint not in mapping})

    bones = report["violating_bones"]
    assert "hand_l" in bones and set(bones) <= set(mapping.values())
    scene = bpy.context.scene
    theme_set = bpy.context.preferences.themes[0].bone_color_sets[2]  # hand_l's THEME03
    # (colours are stored as bytes: compare within 2/255)
    for bone in bones:
        flags = _bone_flags(result, mapping, bone)
        sphere = bpy.data.objects[f"SignGen KALS {bone}"]
        assert sphere.parent is rig and sphere.parent_bone == bone
        for t in sorted({0, int(np.argmax(flags)), int(np.argmin(flags)), len(flags) - 1}):
            scene.frame_set(1 + t)
            pb = rig.pose.bones[bone]
            assert pb[hl.PROP] == int(flags[t]), (bone, t)
            normal = np.array(pb.color.custom.normal)
            assert sphere.hide_render == (not flags[t])
            if flags[t]:
                np.testing.assert_allclose(normal, hl.RED, atol=2 / 255)
            elif bone == "hand_l":
                np.testing.assert_allclose(normal, theme_set.normal, atol=2 / 255)
            elif bone == "lowerarm_l":
                np.testing.assert_allclose(normal, (0.1, 0.6, 0.2), atol=2 / 255)

    scene.frame_set(40)
    hl.clear_highlights(rig)
    assert _snapshot(rig) == before
    assert not hl.has_highlights(rig)


def test_resampled_take_maps_spans_to_scene_frames(rig, phoenix):
    seq, result = phoenix
    _take(rig, seq.num_frames, scene_fps=50.0, start_frame=101)
    report = hl.apply_highlights(rig, result, _bone_for_joint(), markers=True)
    # Timing comes from the baked take: frame i at 25 fps -> 101 + 2 i at 50 fps.
    assert (report["start_frame"], report["scene_fps"], report["source_fps"]) == (101, 50.0, 25.0)
    for entry in report["spans"]:
        assert entry["scene_start"] == 101 + 2 * entry["start"]
        assert entry["scene_end"] == 101 + 2 * entry["end"] + 1
    flags = _bone_flags(result, _bone_for_joint(), "hand_l")
    t = int(np.argmax(flags))
    curve = act.find_fcurve(rig.animation_data.action, 'pose.bones["hand_l"]["signgen_kals"]')
    assert curve.evaluate(101 + 2 * t) == 1.0 and curve.evaluate(101 + 2 * t + 1) == 1.0
    hl.clear_highlights(rig)


def test_rig_without_action_is_restored_exactly(rig, phoenix):
    _, result = phoenix
    before = _snapshot(rig)
    assert rig.animation_data is None
    hl.apply_highlights(rig, result, _bone_for_joint(), scene_fps=25.0, start_frame=1)
    assert rig.animation_data.action.name.startswith("SignGen KALS")
    hl.apply_highlights(rig, result, _bone_for_joint())  # applying again replaces, not stacks
    assert len([m for m in bpy.context.scene.timeline_markers if m.name.startswith("KALS")]) \
        == len(result.spans)
    hl.clear_highlights(rig)
    assert _snapshot(rig) == before
    assert rig.animation_data is None


def test_unknown_bone_in_map_is_a_clear_error(rig, phoenix):
    _, result = phoenix
    joint = result.spans[0].joint
    before = _snapshot(rig)
    with pytest.raises(hl.HighlightError, match="no bone 'Nope'"):
        hl.apply_highlights(rig, result, {joint: "Nope"})
    assert _snapshot(rig) == before  # nothing half-applied


def test_overlay_lists_violating_bones_per_frame_and_stays_off_in_background(rig, phoenix):
    from signgen.signgen_addon import overlay
    seq, result = phoenix
    _take(rig, seq.num_frames)
    mapping = _bone_for_joint()
    hl.apply_highlights(rig, result, mapping)
    scene = bpy.context.scene
    flags = {b: _bone_flags(result, mapping, b) for b in hl.highlighted_bones(rig)}
    busiest = int(np.argmax(sum(f.astype(int) for f in flags.values())))
    for t in sorted({0, 30, busiest, 90}):
        scene.frame_set(1 + t)
        segments = overlay.violating_segments(scene)
        expected = sorted(b for b, f in flags.items() if f[t])
        if t == busiest:
            assert expected, "the busiest frame must show some violating bone"
        assert len(segments) == len(expected)
        world = rig.matrix_world
        heads = sorted(tuple(round(x, 5) for x in world @ rig.pose.bones[b].head)
                       for b in expected)
        assert sorted(tuple(round(x, 5) for x in h) for h, _ in segments) == heads
    assert bpy.app.background and overlay.register_overlay() is False
    assert not overlay.is_registered()
    overlay.unregister_overlay()  # harmless when nothing was registered
    hl.clear_highlights(rig)
    assert overlay.violating_segments(scene) == []


def test_highlights_go_into_a_take_playing_from_the_nla(rig, phoenix):
    seq, result = phoenix
    take = _take(rig, seq.num_frames, scene_fps=25.0, start_frame=11)
    # The take moves to an NLA strip; the rig gets an unrelated active action back.
    anim = rig.animation_data
    slot = anim.action_slot
    track = anim.nla_tracks.new()
    strip = track.strips.new(take.name, 11, take)
    strip.action_slot = slot
    anim.action = None
    before = _snapshot(rig)
    take_curves = len(act.action_fcurves(take))
    report = hl.apply_highlights(rig, result, _bone_for_joint(), action=take)
    assert report["start_frame"] == 11 and report["action"] == take.name
    assert rig.animation_data.action is None
    assert len(act.action_fcurves(take)) > take_curves
    flags = _bone_flags(result, _bone_for_joint(), "hand_l")
    t = int(np.argmax(flags))
    bpy.context.scene.frame_set(11 + t)  # evaluated through the NLA strip
    assert rig.pose.bones["hand_l"][hl.PROP] == 1
    hl.clear_highlights(rig)
    assert len(act.action_fcurves(take)) == take_curves
    assert _snapshot(rig) == before
