"""rigs.fidelity: independent sign-fidelity targets and errors, on the synthetic rig (posed by
the pure FK model from the solver's keyed rotations) with real PHOENIX14T and MediaPipe data;
each metric is shown to catch a deliberately wrong pose."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import load_keypoints
from signgen.rigs import fidelity as fd
from signgen.rigs.gaps import apply_plan, plan_gaps
from signgen.rigs.ik import matrix_to_quaternion
from signgen.rigs.rig_model import axis_angle_matrix
from signgen.rigs.solver import RetargetOptions, retarget

from file_modules import load_module

# the synthetic rig of test_solver (tests/ is no package)
_solver_tests = load_module(Path(__file__).with_name("test_solver.py"), "test_solver_rig")
synthetic_rig = _solver_tests.synthetic_rig


def posed_world(rig, result, tamper=None):
    """bone -> (T, 4, 4) world matrices of the rig posed by the result's keys (FK model)."""
    basis = result.basis_matrices()
    if tamper:
        tamper(basis)
    model = rig.pose(basis, frames=result.num_frames)
    return {n: rig.world_matrix @ m for n, m in model.items()}


def report(seq, options=None, tamper=None):
    rig, bone_map = synthetic_rig()
    result = retarget(seq, rig, bone_map, options=options)
    return fd.fidelity_report(seq.joints, seq.mask, posed_world(rig, result, tamper), rig, bone_map)


@pytest.fixture(scope="module")
def phoenix(shared_data):
    return load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[:3]


@pytest.fixture(scope="module")
def asl(shared_data):
    signs = shared_data / "asl_signs_mediapipe" / "signs"
    # as read, missing hands kept missing (no core gap filling): the solver's gap policy is tested
    return [load_keypoints(signs / f"{name}.json", fill_gaps=False)[0]
            for name in ("hello", "mother", "thank_you")]


def test_place_mode_meets_the_targets_on_phoenix(phoenix):
    """Measured (synthetic rig, 3 PHOENIX dev sentences): wrist median 0.006-0.014 / p95
    0.041-0.050 (keeping the hands' distance to face and sternum moves a wrist by 0.05 sw at
    most; 0.000 / <= 0.021 without), hand shape, thumb, palm ~0 (directions copied in the
    hand)."""
    for seq in phoenix:
        r = report(seq)
        assert r["wrist_err_sw_median"] < 0.02 and r["wrist_err_sw_p95"] < 0.06, r
        assert r["handshape_deg_p95"] < 1.0 and r["thumb_deg_median"] < 1.0, r
        assert r["palm_deg_median"] < 1.0, r
        assert r["untracked_share"] == 0.0 and r["missing_jump_max_deg"] == 0.0


def test_direction_mode_is_caught_by_the_wrist_metric(phoenix):
    """Direction mode copies bone directions, so with the rig's arm/shoulder proportions the
    hand lands elsewhere: 0.11-0.24 shoulder widths median (measured)."""
    for seq in phoenix:
        assert report(seq, RetargetOptions(arm_mode="direction"))["wrist_err_sw_median"] > 0.08


def _turn(bone, axis, deg):
    def tamper(basis):
        rot = axis_angle_matrix(np.array(axis, float) / np.linalg.norm(axis), np.radians(deg))
        basis[bone] = basis[bone].copy()
        basis[bone][:, :3, :3] = basis[bone][:, :3, :3] @ rot
    return tamper


@pytest.mark.parametrize("bone,metric,threshold", [
    ("farm.R", "wrist_err_sw_median", 0.1),         # elbow bent 30 deg more: wrist moves
    ("index1.R", "handshape_deg_p95", 20.0),        # index curled 40 deg
    ("thumb1.L", "thumb_deg_p95", 10.0),            # thumb metacarpal turned 40 deg
    ("hand.L", "palm_deg_median", 16.0),            # hand twisted 40 deg (palm normal: 20)
])
def test_each_metric_catches_a_wrong_pose(phoenix, bone, metric, threshold):
    good = report(phoenix[0])
    bad = report(phoenix[0], tamper=_turn(bone, (1.0, 0.0, 0.0) if bone != "hand.L" else (0.0, 1.0, 0.0), 40.0))
    assert good[metric] < threshold / 4 and bad[metric] > threshold, (good[metric], bad[metric])


def test_contacts_scored_and_broken_contacts_caught(phoenix):
    """A clap (wrists 0.05 apart) is a source contact in every frame: kept in place mode,
    lost when the right arm is swung away."""
    seq = phoenix[0].slice_frames(0, 30)
    joints = seq.joints.copy()
    for t in range(30):   # both hand roots (and arm wrists) 0.05 apart
        mid = (joints[t, 7] + joints[t, 4]) / 2
        for wrist, root, dx in ((7, 8, 0.025), (4, 29, -0.025)):
            joints[t, root:root + 21] += mid + [dx, 0, 0] - joints[t, root]
            joints[t, wrist] = joints[t, root]
    clap = seq.copy(joints=joints)
    good = report(clap)
    assert good["contact_source_frames"] >= 30 and good["contact_recall"] == 1.0, good
    bad = report(clap, tamper=_turn("uarm.R", (0.0, 1.0, 0.0), 45.0))
    assert bad["contact_recall"] < 0.5 and bad["contact_f1"] < good["contact_f1"], bad


def test_no_contact_and_none_made_is_f1_one():
    src = {"hand_hand": np.full(5, 1.0)}
    assert fd.contact_scores(src, {"hand_hand": np.full(5, 0.9)}, {"hand_hand": np.ones(5, bool)}
                             )["contact_f1"] == 1.0
    new = fd.contact_scores(src, {"hand_hand": np.full(5, 0.01)}, {"hand_hand": np.ones(5, bool)})
    assert new["contact_precision"] == 0.0 and new["contact_new_frames"] == 5


def test_untracked_frames_are_reported_not_scored(phoenix):
    """Mask the right hand in frames 10-29 and fill them with garbage: the untracked share
    says so, the errors (tracked frames only) do not change, the solver reports the gap,
    and no hand bone turns > 90 deg next to the gap."""
    seq = phoenix[1]
    joints, conf = seq.joints.copy(), seq.confidence.copy()
    rng = np.random.default_rng(0)
    joints[10:30, 29:50] = rng.normal(size=(20, 21, 3)) * 3
    conf[10:30, 29:50] = 0.0
    holed = seq.copy(joints=joints, confidence=conf)
    rig, bone_map = synthetic_rig()
    result = retarget(holed, rig, bone_map)
    assert result.untracked[10:30, 1].all() and not result.untracked[:10].any()
    assert any("right hand untracked in 20" in line for line in result.report), result.report
    r = fd.fidelity_report(holed.joints, holed.mask, posed_world(rig, result), rig, bone_map)
    assert np.isclose(r["untracked_share"], 20 / (2 * seq.num_frames))
    assert r["palm_deg_median"] < 1.0 and r["handshape_deg_p95"] < 1.0, r
    assert r["missing_jump_max_deg"] < 30.0, r
    # the long gap eases to the rest hand: mid-gap the finger keys are the identity
    mid = result.rotations["index2.R"][20]
    assert abs(abs(mid[0]) - 1.0) < 1e-6


def test_gap_plan_short_and_long():
    tracked = np.ones(40, bool)
    tracked[5:8] = False        # short: interpolated
    tracked[15:35] = False      # long: eased to neutral and back
    plan = plan_gaps(tracked, short=5, ease=4)
    assert plan.short_gaps == 1 and plan.long_gaps == 1
    assert (plan.neutral[5:8] == 0).all() and plan.neutral[25] == 1.0
    assert 0 < plan.neutral[15] < plan.neutral[17] <= 1.0
    # a 170 deg turn across the short gap is split into small steps, never a jump
    q = np.zeros((40, 4))
    q[:, 0] = 1
    q[8:] = matrix_to_quaternion(axis_angle_matrix(np.array([0, 0, 1.0]), np.radians(170)))
    out = apply_plan(q, plan)
    steps = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(out[1:] * out[:-1], -1)), 0, 1)))
    assert steps.max() < 60     # the 4-frame ease of 170 deg: smoothstep's steepest step


def test_slerp_the_way_round_it_is_given():
    """rigs.ik.slerp: the shorter arc by default; shorter=False goes from q0 to q1 as given
    (q1's sign chosen by the caller), here the long way round: 10 deg -> 350 deg apart."""
    from signgen.rigs.ik import slerp
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q1 = -matrix_to_quaternion(axis_angle_matrix(np.array([0, 0, 1.0]), np.radians(10)))
    angle = lambda q: np.degrees(2 * np.arccos(np.clip(abs(q[0]), 0, 1)))  # noqa: E731
    assert np.isclose(angle(slerp(q0, q1, 0.5)), 5.0)
    assert np.isclose(angle(slerp(q0, q1, 0.5, shorter=False)), 175.0)   # 185 deg round
    assert np.allclose(slerp(q0, q1, 1.0, shorter=False), q1)


@pytest.mark.parametrize("gap", [12, 23])
def test_long_gap_eases_one_way_round(gap):
    """A long gap from a finger bent 46 deg to one bent 155 deg backwards (a detector's garbage
    at the gap's edge, seen on DGS train_12): the interpolated pose passes half a turn from
    rest, where slerp's shorter arc to rest swaps sides. One way round per gap: every step
    <= 50 deg (the 6-frame ease of ~205 deg; measured 50), not 134-143 as before."""
    x = np.array([1.0, 0.0, 0.0])
    tracked = np.ones(60, bool)
    tracked[10:10 + gap] = False
    plan = plan_gaps(tracked, short=8, ease=6)
    assert plan.long_gaps == 1
    q = np.zeros((60, 4))
    q[:10] = matrix_to_quaternion(axis_angle_matrix(x, np.radians(46)))
    q[10 + gap:] = matrix_to_quaternion(axis_angle_matrix(x, np.radians(-155)))
    out = apply_plan(q, plan)
    steps = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(out[1:] * out[:-1], -1)), 0, 1)))
    assert steps.max() < 52, steps.round()
    assert np.allclose(np.abs(out[10 + gap // 2, 0]), 1.0)      # mid-gap: the rest hand
    assert np.allclose(out[:10], q[:10]) and np.allclose(out[10 + gap:], q[10 + gap:])


def test_real_mediapipe_with_missing_hands(asl):
    """Real MediaPipe signs with hands missing (one-handed signs: the other hand is never
    detected): measured wrist median <= 0.03, hand shape p95 <= 6, palm median <= 2 deg,
    no missing-data jump over 30 deg; the untracked share is what the file says."""
    for seq in asl:
        r = report(seq)
        tracked = fd.tracked_hands(seq.mask)
        assert np.isclose(r["untracked_share"], 1 - tracked.mean())
        assert r["wrist_err_sw_median"] < 0.05 and r["wrist_err_sw_p95"] < 0.2, (seq.meta["id"], r)
        assert r["handshape_deg_median"] < 3.0 and r["palm_deg_median"] < 3.0, (seq.meta["id"], r)
        assert r["missing_jump_max_deg"] < 30.0, (seq.meta["id"], r)


def _curled(rig, bone_map, degrees: float):
    """The rig with every finger curled `degrees` per joint at rest (real characters' rest
    hands are not flat): each phalanx after the first turned further about the palm's
    radial axis, heads and tails rebuilt down the chain."""
    data = rig.to_dict()
    by_name = {b["name"]: b for b in data["bones"]}
    for side in ("L", "R"):
        for finger in ("index", "middle", "ring", "pinky", "thumb"):
            names = [f"{finger}{j}.{side}" for j in (1, 2, 3)]
            head = np.array(by_name[names[0]]["head"])
            first = np.array(by_name[names[0]]["tail"]) - head
            axis = np.cross(first, [0.0, 0.0, 1.0])
            axis /= np.linalg.norm(axis)
            for j, n in enumerate(names):
                b = by_name[n]
                length = np.linalg.norm(np.array(b["tail"]) - np.array(b["head"]))
                d = axis_angle_matrix(axis, np.radians(degrees * j)) @ (first / np.linalg.norm(first))
                b["head"], b["tail"] = head.tolist(), (head + length * d).tolist()
                b.pop("matrix", None)
                head = head + length * d
    from signgen.rigs.rig_model import Rig
    return Rig.from_dict(data), bone_map


@pytest.mark.parametrize("variant", ["2-bone", "3-bone+metacarpals", "curled-rest-30deg"])
def test_hand_shapes_on_finger_variants(phoenix, variant):
    """Finger flexion/abduction and the thumb match the source's on rigs with 2-bone fingers
    (thumb included: no IP/DIP), with metacarpals, and with a curled rest hand. Measured:
    ~0 deg, except with metacarpals: aimed at the signer's knuckles with the rig's own
    lengths they reshape the palm the angles are measured in (medians 0.3-0.45 deg, p95 9.3
    hand shape / 10.0 thumb, palm normal 1.6 median; the WebXR hands show the same, docs/retargeting.md)."""
    rig, bone_map = synthetic_rig()
    if variant == "2-bone":
        rig, bone_map = _solver_tests._finger_variant(rig, bone_map, 2, False)
    elif variant.startswith("3-bone"):
        rig, bone_map = _solver_tests._finger_variant(rig, bone_map, 3, True)
    else:
        rig, bone_map = _curled(rig, bone_map, 30.0)
    seq = phoenix[0]
    result = retarget(seq, rig, bone_map)
    r = fd.fidelity_report(seq.joints, seq.mask, posed_world(rig, result), rig, bone_map)
    if variant.startswith("3-bone"):
        assert r["handshape_deg_median"] < 1.0 and r["handshape_deg_p95"] < 12.0, r
        assert r["thumb_deg_median"] < 1.0 and r["thumb_deg_p95"] < 12.0, r
    else:
        assert r["handshape_deg_p95"] < 0.5 and r["thumb_deg_p95"] < 0.5, r
    assert r["palm_deg_median"] < (2.0 if variant.startswith("3-bone") else 0.5), r   # 1.6 measured
    if variant == "2-bone":
        assert "dip" not in r["per_joint_median_deg"]     # measured on the joints it has
    # and a rig left with its rest curl (fingers not animated) is caught
    if variant.startswith("curled"):
        def rest_fingers(basis):
            for name in list(basis):
                if name[:-2].rstrip("123") in ("index", "middle", "ring", "pinky", "thumb"):
                    basis[name] = np.tile(np.eye(4), (len(basis[name]), 1, 1))
        bad = fd.fidelity_report(seq.joints, seq.mask, posed_world(rig, result, rest_fingers),
                                 rig, bone_map)
        assert bad["handshape_deg_median"] > 10, bad


def test_untracked_spans_for_the_kals_panel():
    from signgen.rigs.gaps import untracked_spans
    mask = np.zeros((10, 2), bool)
    mask[2:5, 0] = True
    mask[7:, 1] = True
    spans = untracked_spans(mask, fps=25.0)
    assert [(s["side"], s["start"], s["stop"]) for s in spans] == [("left", 2, 5), ("right", 7, 10)]
    assert spans[0]["category"] == "untracked" and spans[1]["stop_s"] == 0.4


@pytest.mark.parametrize("sign", ["house", "when"])
def test_hand_to_hand_contacts_kept(shared_data, sign):
    """Real MediaPipe signs whose hands touch: the rig's longer palms keep them apart unless
    place mode's hand-contact correction moves the wrists (measured on the synthetic rig:
    F1 1.0 with it, 0.0 / 0.62 without; the wrists move <= 0.08 sw at p95)."""
    seq = load_keypoints(shared_data / "asl_signs_mediapipe" / "signs" / f"{sign}.json",
                         fill_gaps=False)[0]
    kept = report(seq)
    plain = report(seq, RetargetOptions(hand_contacts=False))
    assert kept["contact_source_frames"] >= 9 and kept["contact_f1"] >= 0.95, kept
    assert plain["contact_f1"] < 0.7, plain
    assert kept["wrist_err_sw_p95"] < 0.12, kept


@pytest.fixture(scope="module")
def dgs(shared_data):
    test = shared_data / "dgs_corpus_sample" / "test"
    return {name: load_keypoints(test / f"{name}_original.pose")[0]
            for name in ("test_11", "test_16")}


@pytest.mark.parametrize("name", ["phoenix1", "test_11", "test_16"])
def test_wrist_limit_adds_no_wrist_violations(phoenix, dgs, name):
    """Place mode reaches the signer's wrist with the rig's own arm, so the forearm can meet
    the data's palm at angles past the KALS wrist limit where the signer's wrist is within
    it. Measured on the synthetic rig without the wrist limit: PHOENIX dev 1 5 angle-frames
    (worst 81 deg past), DGS test_11 22 (48 deg), test_16 24 (67 deg); with it (default) none
    past by more than 0.5 deg, the wrist where it was, the palm median 0 (p95 0 / 0.3 / 19.5
    deg: where no elbow swivel is enough the hand turns onto the limit)."""
    seq = phoenix[1] if name == "phoenix1" else dgs[name]
    off = report(seq, RetargetOptions(wrist_limit=False))
    on = report(seq)
    assert off["wrist_new_violations"] >= 5 and off["wrist_new_excess_max_deg"] > 40, off
    assert on["wrist_new_violations"] == 0 and on["wrist_new_excess_max_deg"] < 0.6, on
    assert abs(on["wrist_err_sw_p95"] - off["wrist_err_sw_p95"]) < 1e-6
    assert on["palm_deg_median"] < 0.01 and on["palm_deg_p95"] < 21.0, on
    assert on["handshape_deg_p95"] < 0.01, on     # the fingers turn with the hand


@pytest.mark.parametrize("source,index", [("phoenix", 0), ("dgs", "test_8"), ("dgs", "test_13")])
def test_face_and_chest_distances_kept(shared_data, phoenix, source, index):
    """The rig's bigger hand (and its other face) makes and breaks face / chest contacts the
    signer's hand does not; keeping each hand's distance to the face and the sternum
    (rigs.proximity, within 0.02 sw, the wrist moved 0.05 sw at most) brings them back.
    Measured on the synthetic rig, contact F1 without -> with: PHOENIX dev 0 0.966 -> 1.0
    (1 lost chest contact of 15), DGS test_8 0.941 -> 1.0, test_13 0.955 -> 0.990 (one
    contact frame of 53 still lost); no new contact; wrist median <= 0.018, p95 0.050."""
    if source == "phoenix":
        seq = phoenix[index]
    else:
        seq = load_keypoints(shared_data / "dgs_corpus_sample" / "test" / f"{index}_original.pose")[0]
    off = report(seq, RetargetOptions(body_contacts=False))
    on = report(seq)
    assert off["contact_f1"] < 0.97 and on["contact_f1"] > max(0.985, off["contact_f1"] + 0.03), (off, on)
    assert on["contact_new_frames"] == 0 and on["contact_recall"] > 0.98, on
    assert on["wrist_err_sw_median"] < 0.03 and on["wrist_err_sw_p95"] < 0.052, on


def test_drop_hand_tracking_makes_half_untracked_takes(shared_data):
    """scripts/drop_hand_tracking.py (the phone-capture stand-in): each hand loses about the
    share asked for (measured 0.50-0.56 on DGS train_12 for seeds 0-2), the arm keypoints and
    every value are kept, the same seed gives the same take, a bad share is refused."""
    from file_modules import load_script
    from signgen.core.skeleton import ARM_JOINTS, HAND_SIZE, HAND_START, SIDES
    drop = load_script("drop_hand_tracking.py", "drop_hand_tracking_test")
    raw = load_keypoints(shared_data / "dgs_corpus_sample" / "train" / "train_12_original.pose",
                         fill_gaps=False)[0]
    for seed in (0, 1, 2):
        out = drop.drop_hands(raw, 0.5, seed)
        for side in SIDES:
            lost = ~fd.tracked_hands(out.mask)[:, SIDES.index(side)]
            assert 0.48 <= lost.mean() <= 0.6, (seed, side, lost.mean())
            hand = slice(HAND_START[side], HAND_START[side] + HAND_SIZE)
            assert (out.confidence[lost, hand] == 0).all()
        arms = [j for side in SIDES for j in ARM_JOINTS[side]]
        assert np.array_equal(out.confidence[:, arms], raw.confidence[:, arms])
        assert np.array_equal(out.joints, raw.joints)
    assert np.array_equal(drop.drop_hands(raw, 0.5, 1).confidence, drop.drop_hands(raw, 0.5, 1).confidence)
    assert not np.array_equal(drop.drop_hands(raw, 0.5, 1).confidence, drop.drop_hands(raw, 0.5, 2).confidence)
    with pytest.raises(ValueError):
        drop.drop_hands(raw, 1.0)
