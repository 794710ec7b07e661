"""The KALS check on real PHOENIX sequences, with violations injected on known frames."""
from __future__ import annotations

import json

import numpy as np
import pytest

from signgen.core import kals
from signgen.core import kinematics as kin
from signgen.core import skeleton as sk
from signgen.core.io.skels import read_skels


@pytest.fixture(scope="module")
def phoenix(shared_data):
    return read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")


def _pairs(result: kals.KalsResult, rule: str, joint: int) -> set[int]:
    return set(np.flatnonzero(result.rule_flags(rule)[:, joint]).tolist())


def _precision_recall(found: set[int], baseline: set[int], injected: set[int]) -> tuple[float, float]:
    """Precision and recall of the injected frames; a flag the unmodified sequence already had
    (its own measurement) is neither a hit nor a false alarm."""
    hits = found & injected
    false_alarms = found - injected - baseline
    precision = len(hits) / max(len(hits) + len(false_alarms), 1)
    return precision, len(hits) / len(injected)


def test_stretched_forearm_is_found_on_its_frames(phoenix):
    for seq in phoenix:
        joints = seq.joints.astype(np.float64)
        frames = np.arange(10, min(40, seq.num_frames - 5))
        stretched = joints.copy()
        elbow, wrist = sk.R_ELBOW, sk.R_WRIST
        moved = [wrist] + list(range(sk.RIGHT_HAND.start, sk.RIGHT_HAND.stop))
        delta = 0.10 * (joints[frames, wrist] - joints[frames, elbow])
        stretched[np.ix_(frames, moved)] += delta[:, None, :]  # forearm 10 % longer, hand rigid
        reference = kin.reference_bone_lengths(joints, seq.mask)
        before = kals.check(joints, seq.mask, reference)
        after = kals.check(stretched, seq.mask, reference)
        precision, recall = _precision_recall(_pairs(after, "bone_length", wrist),
                                              _pairs(before, "bone_length", wrist),
                                              set(frames.tolist()))
        assert precision >= 0.95 and recall >= 0.95, (seq.meta.get("id"), precision, recall)
        # a rigid hand keeps its own bones and angles: only the forearm bone is new
        new_bones = {s.detail for s in after.spans if s.rule == "bone_length"} - \
                    {s.detail for s in before.spans if s.rule == "bone_length"}
        assert new_bones <= {"right_elbow->right_wrist"}


def _rotate(points: np.ndarray, centre: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    d = points - centre
    cos, sin = np.cos(angle), np.sin(angle)
    return centre + d * cos + np.cross(axis, d) * sin + np.outer(d @ axis, axis) * (1 - cos)


def test_elbow_bent_past_its_limit_is_found(phoenix):
    """Bend elbows that were inside the anatomical range (0-150) to 165 degrees on known frames."""
    angle = kin.ANGLE_NAMES.index("left_elbow_flexion")
    anatomical = kals.KalsThresholds.anatomical()
    limit = anatomical.angle_limits()[angle, 1]
    tested = 0
    for seq in phoenix:
        joints = seq.joints.astype(np.float64)
        before = kals.check(joints, seq.mask, thresholds=anatomical)
        inside = np.flatnonzero(before.angle_excess[:, angle] == 0)
        frames = [int(f) for f in inside[1::2][:15]]  # every other one: isolated spans too
        if len(frames) < 5:
            continue
        tested += 1
        bent = joints.copy()
        moved = [sk.L_WRIST] + list(range(sk.LEFT_HAND.start, sk.LEFT_HAND.stop))
        for f in frames:  # fold the forearm (hand rigidly with it) to limit + 15 degrees
            shoulder, elbow, wrist = joints[f, sk.L_SHOULDER], joints[f, sk.L_ELBOW], joints[f, sk.L_WRIST]
            axis = np.cross(elbow - shoulder, wrist - elbow)
            current = kin.joint_angles(joints[f])[angle]
            bent[f, moved] = _rotate(joints[f, moved], elbow, axis, np.radians(limit + 15 - current))
        after = kals.check(bent, seq.mask, kin.reference_bone_lengths(joints, seq.mask), anatomical)
        assert np.allclose(kin.joint_angles(bent[frames])[:, angle], limit + 15, atol=1e-3)
        precision, recall = _precision_recall(_pairs(after, "joint_angle", sk.L_ELBOW),
                                              _pairs(before, "joint_angle", sk.L_ELBOW), set(frames))
        assert precision >= 0.95 and recall >= 0.95, (seq.meta.get("id"), precision, recall)
        spans = [s for s in after.spans if s.detail == "left_elbow_flexion" and s.start == frames[0]]
        assert spans and spans[0].peak == pytest.approx(15.0, abs=0.01)
        # a rigid fold changes no bone length and no wrist or finger angle
        assert {s.detail for s in after.spans} - {s.detail for s in before.spans} <= {"left_elbow_flexion"}
    assert tested >= 2


def test_flags_on_the_unmodified_sample_are_its_own_measurements(phoenix):
    """Every flag on real data is backed by a measured excess; with calibrated limits few remain."""
    for seq in phoenix:  # default thresholds = the calibrated limits
        result = kals.check(seq.joints, seq.mask)
        for span in result.spans:
            assert span.peak > 0
            if span.rule == "bone_length":
                b = sk.BONE_NAMES.index(span.detail)
                assert np.nanmax(np.abs(result.bone_error[span.start:span.end + 1, b])) > 0.05
            if span.rule == "joint_angle":
                a = kin.ANGLE_NAMES.index(span.detail)
                assert (result.angle_excess[span.start:span.end + 1, a] > 0).all()
        # limits calibrated on the training split leave only the tails of unseen sentences
        assert (result.angle_excess > 0).mean() < 0.03
        strict = kals.check(seq.joints, seq.mask, thresholds=kals.KalsThresholds.anatomical())
        assert (strict.angle_excess > 0).sum() >= (result.angle_excess > 0).sum()


def test_symmetry_rule_only_when_asked_and_text_gate():
    rng = np.random.default_rng(3)
    pose = rng.normal(scale=0.3, size=(6, 50, 3))
    pose = 0.5 * (pose + sk.mirror_sagittal(pose))  # mirror-symmetric by construction
    assert not [s for s in kals.check(pose, symmetric=True).spans if s.rule == "symmetry"]
    pose[2:4, sk.R_WRIST, 1] += 0.5
    spans = [s for s in kals.check(pose, symmetric=True).spans if s.rule == "symmetry"]
    assert [(s.joint, s.start, s.end) for s in spans] == [("right_wrist", 2, 3)]
    assert not [s for s in kals.check(pose, symmetric=False).spans if s.rule == "symmetry"]
    assert kals.is_symmetric_text("morgen gibt es regen") and not kals.is_symmetric_text("hallo")


def test_symmetry_indicator_is_per_frame():
    rng = np.random.default_rng(4)
    pose = rng.normal(scale=0.3, size=(40, 50, 3))  # not symmetric anywhere
    # "regen" is the 2nd of 4 glosses: without timings it owns frames 10-19 of 40
    gate = kals.symmetric_frames("morgen regen", 40, gloss="MORGEN REGEN NORD SUED")
    assert np.flatnonzero(gate).tolist() == list(range(10, 20))
    flagged = {s.start for s in kals.check(pose, symmetric=gate).spans if s.rule == "symmetry"}
    assert flagged and min(flagged) >= 10
    assert all(s.end <= 19 for s in kals.check(pose, symmetric=gate).spans if s.rule == "symmetry")
    # gloss timings place it exactly (seconds at 25 fps)
    timed = kals.symmetric_frames("", 40, timings=[("HAUS", 0.4, 0.8), ("ICH", 0.8, 1.6)])
    assert np.flatnonzero(timed).tolist() == list(range(10, 20))
    assert not kals.symmetric_frames("hallo welt", 40).any()
    with pytest.raises(ValueError, match="one flag per frame"):
        kals.check(pose, symmetric=gate[:5])


def test_hand_inside_the_torso(phoenix):
    joints = phoenix[0].joints.astype(np.float64).copy()
    chest = 0.5 * (joints[:, sk.L_SHOULDER] + joints[:, sk.R_SHOULDER]) + [0.0, -0.6, -0.1]
    offset = chest[:8] - joints[:8, sk.RIGHT_HAND_START]
    joints[:8, sk.RIGHT_HAND] += offset[:, None, :]  # push the right hand into the chest
    result = kals.check(joints)
    torso = {(s.joint, s.start) for s in result.spans if s.rule == "torso"}
    assert ("right_hand_wrist", 0) in torso
    assert result.torso_depth[:8, sk.RIGHT_HAND_START].min() > 0.05


def test_report_json(tmp_path, phoenix):
    result = kals.check(phoenix[0].joints, phoenix[0].mask)
    path = tmp_path / "kals.json"
    kals.write_report(result, path, source="dev.skels")
    data = json.loads(path.read_text())
    assert data["num_spans"] == len(result.spans) == len(data["spans"])
    assert 0.0 <= data["kvr"] <= 1.0 and data["source"] == "dev.skels"
    if data["spans"]:
        assert set(data["spans"][0]) == {"rule", "joint", "detail", "start", "end", "frames", "peak"}


def test_masked_joints_are_never_flagged(phoenix):
    seq = phoenix[0]
    joints = seq.joints.astype(np.float64).copy()
    mask = seq.mask.copy()
    joints[:, sk.RIGHT_HAND] = 0.0  # garbage where the detector lost the hand...
    mask[:, sk.RIGHT_HAND] = False  # ...and said so
    result = kals.check(joints, mask)
    assert not result.joint_flags[:, sk.RIGHT_HAND.start + 1:sk.RIGHT_HAND.stop].any()


def test_kvr_leaves_out_frames_with_nothing_measured(phoenix):
    """A frame where the detector saw no joint is no evidence of validity: KVR is taken over
    the frames with some bone or angle measured (DGS ground truth's "1 %" valid frames were
    exactly such empty frames)."""
    seq = phoenix[0]
    limits = kals.KalsThresholds(limits=kals.calibrated_limits())
    full = kals.check(seq.joints, seq.mask, thresholds=limits)
    assert full.frame_measured.all() and 0.05 < full.kvr < 0.95
    mask = seq.mask.copy()
    mask[:20] = False                              # twenty frames with no joint detected
    blind = kals.check(seq.joints, mask, thresholds=limits)
    assert not blind.frame_measured[:20].any() and blind.frame_measured[20:].all()
    assert blind.frame_valid[:20].all()            # nothing there to break a rule ...
    assert blind.kvr == pytest.approx(blind.frame_valid[20:].mean())   # ... and not counted
    assert blind.kvr < blind.frame_valid.mean()    # what counting them would have claimed
    mask[:] = False
    assert kals.check(seq.joints, mask).kvr == 1.0   # nothing measured at all: nothing broken
