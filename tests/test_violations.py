"""core.violations on real data: the KALS spans of the planner's take of the issue's sentence
and of a PHOENIX14T clip, merged per (layer, rule, bone), with severities checked against the
raw KALS arrays (not against the spans they were made from)."""
from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest

from signgen.core import kals
from signgen.core import violations as V
from signgen.core.io.skels import read_skels
from signgen.core.skeleton import JOINT_NAMES, LEFT_HAND, RIGHT_HAND

SENTENCE = "und nun die wettervorhersage für morgen. #Anna"


@pytest.fixture(scope="module")
def anna():
    from signgen.planner import planner
    seq = planner.plan_and_generate(SENTENCE, sign_language="gsg", generator=None,
                                    seed=0).sequence
    result = kals.check(seq.joints, seq.mask,
                        symmetric=kals.is_symmetric_text(seq.text, seq.gloss))
    return seq, result


@pytest.fixture(scope="module")
def phoenix(shared_data: Path):
    seq = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[1]
    return seq, kals.check(seq.joints, seq.mask)


def _covering(rows, span):
    group = V.group_joint(span.rule, span.joint)
    return [r for r in rows if r.rule == span.rule and r.group == group
            and r.start <= span.start and span.end <= r.end]


@pytest.mark.parametrize("data", ["anna", "phoenix"])
def test_every_span_lands_in_exactly_one_row_and_rows_are_apart(data, request):
    _seq, result = request.getfixturevalue(data)
    rows = V.merge(result.spans)
    for span in result.spans:
        assert len(_covering(rows, span)) == 1, span
    assert sum(r.num_spans for r in rows) == len(result.spans)
    by_group: dict = {}
    for r in rows:
        by_group.setdefault((r.layer, r.rule, r.group), []).append(r)
    for members in by_group.values():
        members.sort(key=lambda r: r.start)
        for a, b in zip(members, members[1:]):
            assert b.start - a.end - 1 > V.DEFAULT_MAX_GAP  # else they would be one row
    scores = [r.score for r in rows]
    assert scores == sorted(scores, reverse=True)


def test_issue_sentence_folds_to_a_handful_of_rows(anna):
    _seq, result = anna
    rows = V.merge(result.spans)
    # measured with the retrained bundled checkpoint (parent-relative, rest ends) and the
    # letters' finger depth chosen on load (core.finger_depth): 2 source spans, both
    # joint_angle on the left wrist -> 1 row (before the finger depth also 2 on the letter A's
    # right pinky PIP, 4.7 deg past its limit: 4 -> 3); the old checkpoint's 14 torso spans
    # are gone (its hands no longer dip into the torso)
    assert (len(result.spans), len(rows)) == (2, 1)
    assert {r.rule for r in rows} == {"joint_angle"}
    worst = rows[0]
    assert (worst.rule, worst.label, worst.start, worst.end) == ("joint_angle", "L hand", 55, 58)
    assert worst.num_spans == 2  # two wrist spans 1 frame apart folded into one row


def test_torso_rows_name_the_hand_with_fingers_as_detail(phoenix):
    _seq, result = phoenix
    torso = [r for r in V.merge(result.spans) if r.rule == "torso"]
    assert {r.label for r in torso} == {"L hand", "R hand"}
    # measured: 8 torso spans on finger joints -> 4 rows; frame 67's five left-hand joints
    # (thumb cmc, index mcp/pip/dip/tip) are one "L hand" row
    assert (sum(r.num_spans for r in torso), len(torso)) == (8, 4)
    five = next(r for r in torso if r.start == 67)
    assert (five.label, five.end, len(five.joints), five.num_spans) == ("L hand", 67, 5, 5)


def _independent_severity(result, row) -> float:
    """The row's severity recomputed from the KALS arrays over its frames."""
    frames = slice(row.start, row.end + 1)
    t = kals.KalsThresholds()
    if row.rule == "torso":
        hand = LEFT_HAND if row.group.startswith("left") else RIGHT_HAND
        return float(result.torso_depth[frames, hand].max() - t.torso_margin)
    if row.rule == "joint_angle":
        from signgen.core import kinematics as kin
        cols = [i for i, j in enumerate(kin.ANGLE_JOINTS) if JOINT_NAMES[j] == row.group]
        return float(result.angle_excess[frames][:, cols].max())
    if row.rule == "bone_length":
        from signgen.core.skeleton import BONES
        cols = [i for i, (_p, c) in enumerate(BONES) if JOINT_NAMES[c] == row.group]
        return float((np.nanmax(np.abs(result.bone_error[frames][:, cols])) - 0.05) * 100)
    raise AssertionError(row.rule)


@pytest.mark.parametrize("data", ["anna", "phoenix"])
def test_severity_is_how_far_past_the_limit_in_the_rules_unit(data, request):
    _seq, result = request.getfixturevalue(data)
    rows = V.merge(result.spans)
    assert rows
    for row in rows:
        assert row.severity > 0
        assert row.severity == pytest.approx(_independent_severity(result, row), abs=1e-6)
        assert row.unit == {"torso": "SW", "joint_angle": "°", "bone_length": "%"}[row.rule]


def test_phoenix_clip_rules_and_summary(phoenix):
    _seq, result = phoenix
    rows = V.merge(result.spans)
    assert len(rows) < len(result.spans)
    summary = V.summarize(rows)
    assert {s.rule for s in summary} == {r.rule for r in rows}
    for s in summary:
        mine = [r for r in rows if r.rule == s.rule]
        assert s.count == len(mine) and s.worst == max(r.severity for r in mine)
        flagged = result.rule_flags(s.rule).any(axis=1)
        # the rule's rows cover at least every flagged frame (merging may bridge short gaps)
        assert s.frames >= int(flagged.sum())
    texts = [s.text() for s in summary]
    assert all(len(t) <= 28 for t in texts), texts  # one short line per rule


def test_gap_merges_flickers_and_bones_group_joints():
    span = lambda joint, a, b, peak=0.1, rule="torso", layer="rig": types.SimpleNamespace(
        rule=rule, joint=joint, detail="inside torso", start=a, end=b, peak=peak, layer=layer)
    spans = [span("left_hand_index_tip", 10, 12), span("left_hand_thumb_tip", 16, 18, 0.2),
             span("left_hand_index_tip", 23, 24), span("left_hand_index_tip", 10, 12,
                                                        layer="source"),
             span("left_hand_index_pip", 40, 41, 20.0, "joint_angle"),
             span("left_hand_index_dip", 41, 44, 30.0, "joint_angle")]
    rows = V.merge(spans, {"left_hand_wrist": "hand.L", "left_hand_index_pip": "f_index.02.L",
                           "left_hand_index_dip": "f_index.02.L"},
                   role_for_bone={"f_index.02.L": "left_index_2"})
    rig_torso = sorted((r.start, r.end) for r in rows if r.rule == "torso" and r.layer == "rig")
    assert rig_torso == [(10, 18), (23, 24)]  # gap 3 merges, gap 4 does not
    assert [r.layer for r in rows if r.rule == "torso"].count("source") == 1
    angle = next(r for r in rows if r.rule == "joint_angle")
    assert (angle.start, angle.end, angle.label, angle.severity) == (40, 44, "L index 2", 30.0)
    assert angle.score == pytest.approx(3.0)
    assert V.merge(spans, max_gap=5)[0].num_spans >= 2
    with pytest.raises(ValueError):
        V.merge(spans, max_gap=-1)
    with pytest.raises(ValueError):
        V.severity("speed", 1.0)


def test_short_names_and_texts():
    assert V.short_name("left_hand_wrist") == "L hand"
    assert V.short_name("right_hand_pinky_pip") == "R pinky pip"
    assert V.short_name("right_upper_arm") == "R arm"
    assert V.short_name("nose") == "nose"
    assert V.format_frames(5, 5) == "5" and V.format_frames(5, 9) == "5-9"
    assert V.format_severity(13.67, "°") == "13.7°"
    assert V.format_severity(0.1234, "SW") == "0.12 SW"
