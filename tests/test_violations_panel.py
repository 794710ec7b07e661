"""The violations list on the issue's take ("und nun die wettervorhersage für morgen. #Anna" on
the default character): merged rows worst first, texts that fit a default-width sidebar, the
layer / rule / severity filter, the tooltip, jump-to and select-bone, and the JSON reports."""
from __future__ import annotations

import json
import types

import pytest

bpy = pytest.importorskip("bpy")

from signgen.core import violations as V  # noqa: E402
from signgen.app import take as pipeline  # noqa: E402
from signgen.app.keypoints import generate_keypoints  # noqa: E402
from signgen.core.roles import bone_for_joint  # noqa: E402
from signgen.operators.common import show_take  # noqa: E402
from signgen.app.blender import highlight as hl  # noqa: E402

pytestmark = pytest.mark.bpy
SENTENCE = "und nun die wettervorhersage für morgen. #Anna"


@pytest.fixture(scope="module")
def take(addon):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.signgen.add_default_character()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    rig = bpy.data.objects["SignGen Character"]
    seq, _words = generate_keypoints(SENTENCE)
    result = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions())
    show_take(scene.signgen, result)  # the operators' step: the take into the panel
    return rig, seq, result


def test_rows_are_the_merged_spans_worst_first(take):
    rig, _seq, result = take
    items = bpy.context.scene.signgen.violations
    # measured on bpy 5.0.1 with the retrained checkpoint (rest ends, parent-relative), the
    # place-mode retarget with its wrist limit and the fingerspelled letters' finger depth
    # chosen on load (core.finger_depth): 5 KALS spans (source 2 joint_angle on the left
    # wrist; rig 2 joint_angle, 1 torso) -> 3 rows (before the finger depth: 9 spans -> 7
    # rows, the letter A's right pinky PIP 4.7 deg past its limit on both layers; before the
    # wrist limit: 14 spans -> 9 rows; old checkpoint, direction mode: 96 spans -> 15 rows)
    assert 4 <= len(result.spans) <= 7 and len(items) == len(result.violations) <= 5
    assert len(items) < len(result.spans)
    # the rig's wrist is flagged only where the signer's is (issue 9: no new wrist violations)
    wrists = [sp for sp in result.spans if "wrist" in sp.detail]
    for span in (sp for sp in wrists if sp.layer == "rig"):
        assert any(sp.layer == "source" and sp.detail == span.detail and sp.start <= span.end
                   and span.start <= sp.end for sp in wrists), span
    scores = [it.score for it in items]
    assert scores == sorted(scores, reverse=True)
    assert sum(it.num_spans for it in items) == len(result.spans)
    top = items[0]
    # measured: the rig's left wrist deviation, 31.7 deg past its limit, scene frames 56-59,
    # where the source's is 16.5 deg past (the wrist limit lets the rig bend <= 15 deg further)
    assert (top.layer, top.rule, top.label) == ("rig", "joint_angle", "L hand")
    assert top.bone in rig.pose.bones and top.unit == "°" and 26.0 < top.severity < 36.0
    # every raw span's scene frames lie inside its row (same layer, rule, bone)
    bones = bone_for_joint(result.match.bone_map)
    for span in result.spans:
        bone = bones[V.group_joint(span.rule, span.joint)]
        first, last = V.scene_frames(span.start, span.end, 1, 1.0)
        assert any(it.layer == span.layer and it.rule == span.rule and it.bone == bone
                   and it.frame_start <= first and last <= it.frame_end for it in items)


def test_row_texts_fit_a_default_width_sidebar(take):
    """The row's two columns hold their text at Blender 4.x's default sidebar (220 px)."""
    from signgen.signgen_addon import ui_lists, ui_text
    row_px = ui_text.panel_text_px(ui_text.DEFAULT_SIDEBAR_PX) - ui_text.LIST_CHROME_PX
    for item in bpy.context.scene.signgen.violations:
        label, frames = ui_lists.row_texts(item)
        assert ui_text.label_width(label, icon=True) <= ui_lists.ROW_SPLIT * row_px, label
        assert ui_text.label_width(frames) <= (1 - ui_lists.ROW_SPLIT) * row_px, frames
    panel_px = ui_text.panel_text_px(None)
    rules = V.summarize(take[2].violations) + [V.RuleSummary("symmetry", 12, 1.23, "SW", 9),
                                                V.RuleSummary("bone_length", 12, 23.4, "%", 9)]
    for summary in rules:  # the take's rules and the two widest other ones
        left, right = summary.parts()
        # a row of two labels: Blender gives each its width while the sum fits
        assert ui_text.label_width(left, icon=True) + ui_text.label_width(right) <= panel_px
    # the status line the issue saw cut is wrapped into rows that each fit
    status = f"Take: {bpy.context.scene.signgen.last_action}"
    room = ui_text.panel_text_px(None) - ui_text.PAD_PX - ui_text.ICON_PX
    lines = ui_text.wrap(status, room)
    assert len(lines) >= 2 and " ".join(lines) == status
    assert all(ui_text.text_width(line) <= room for line in lines)


def test_filter_by_layer_rule_and_severity(take):
    from signgen.signgen_addon.ui_lists import SIGNGEN_UL_violations
    settings = bpy.context.scene.signgen
    items = settings.violations
    fake = types.SimpleNamespace(filter_name="", bitflag_filter_item=1 << 30)

    def shown() -> list:
        flags, order = SIGNGEN_UL_violations.filter_items(fake, bpy.context, settings,
                                                          "violations")
        assert order == []
        return [it for it, f in zip(items, flags) if f]

    assert len(shown()) == len(items)
    settings.violation_layer = 'rig'
    assert shown() and all(it.layer == "rig" for it in shown())
    settings.violation_rule = 'joint_angle'
    assert shown() and all(it.rule == "joint_angle" and it.layer == "rig" for it in shown())
    settings.violation_layer, settings.violation_rule = 'ALL', 'ALL'
    settings.violation_min_score = 1.0
    assert 0 < len(shown()) < len(items) and all(it.score >= 1.0 for it in shown())
    settings.violation_min_score = 0.0
    fake.filter_name = "thumb"
    found = shown()  # matches the row's bone or any of its joints: the "R hand" torso row,
    # whose joint is the right thumb's CMC
    assert any("thumb" in it.joints_text for it in found) and len(found) < len(items)
    assert all("thumb" in f"{it.label} {it.joints_text}" for it in found)
    fake.filter_name = ""


def test_tooltip_jump_and_select(take):
    rig = take[0]
    scene = bpy.context.scene
    settings = scene.signgen
    row = max(range(len(settings.violations)), key=lambda i: settings.violations[i].frame_start)
    item = settings.violations[row]
    op = bpy.ops.signgen.jump_to_violation
    text = type(op.get_rna_type()).__name__  # registered
    assert text
    from signgen.operators.bake_ops import SIGNGEN_OT_jump_to_violation as jump
    tip = jump.description(bpy.context, types.SimpleNamespace(index=row))
    assert item.bone in tip and V.format_frames(item.frame_start, item.frame_end) in tip
    assert "past the limit" in tip
    scene.frame_set(1)
    assert op(index=row) == {'FINISHED'}
    assert scene.frame_current == item.frame_start and settings.violation_index == row
    assert rig.data.bones.active.name == item.bone


def test_json_reports_hold_the_merged_rows(take, tmp_path):
    rig, seq, result = take
    bones = bone_for_joint(result.match.bone_map)
    report = hl.apply_highlights(rig, result.kals, bones, action=result.action,
                                 report_path=tmp_path / "kals.json",
                                 violations=result.violations)
    saved = json.loads((tmp_path / "kals.json").read_text())
    assert len(saved["spans"]) == len(result.spans)
    rows = saved["violations"]
    assert len(rows) == len(result.violations) == len(bpy.context.scene.signgen.violations)
    for entry, item in zip(rows, bpy.context.scene.signgen.violations):
        assert (entry["bone"], entry["scene_frame_start"], entry["scene_frame_end"]) == \
            (item.bone, item.frame_start, item.frame_end)
        assert entry["severity"] == pytest.approx(item.severity, abs=1e-4)
    assert {s["rule"] for s in saved["summary"]} == {r["rule"] for r in rows}
    assert report["violations"] == rows
