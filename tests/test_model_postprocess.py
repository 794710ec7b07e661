"""Kinematic clean-up: exact bone lengths, elbow/finger angles inside limits, small change."""
from __future__ import annotations

import numpy as np

from signgen.core import kals
from signgen.core import kinematics as kin
from signgen.core.io.skels import read_skels
from signgen.model.postprocess import _HINGES, kinematic_cleanup


def test_cleanup_fixes_noisy_real_poses(shared_data) -> None:
    seq = read_skels(shared_data / "phoenix14t_pt50" / "train.skels")[1]
    rng = np.random.default_rng(0)
    noisy = seq.joints + rng.normal(0, 0.03, seq.joints.shape).astype(np.float32)
    assert kals.check(noisy).kvr < 0.05  # noise breaks the 5 % bone rule everywhere
    ref = kin.reference_bone_lengths(seq.joints)
    clean = kinematic_cleanup(noisy, reference=ref)
    np.testing.assert_allclose(kin.bone_lengths(clean), np.broadcast_to(ref, (len(clean), len(ref))),
                               rtol=1e-4)
    angles = kin.joint_angles(clean)
    limits = kin.limits_array()
    hinge_cols = sorted(col for col, _ in _HINGES.values())
    assert (angles[:, hinge_cols] <= limits[hinge_cols, 1] + 1e-3).all()
    assert (angles[:, hinge_cols] >= limits[hinge_cols, 0] - 1e-3).all()
    assert kals.check(clean, reference_lengths=ref).kvr > 0.8
    # directions keep their noise, so errors add up along the chains, but the arms stay close
    err = np.linalg.norm(clean - seq.joints, axis=-1)
    assert err[:, :8].mean() < 0.1 and err.mean() < 0.3


def test_cleanup_is_identity_on_valid_ground_truth(shared_data) -> None:
    seq = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[0]
    angles = kin.joint_angles(seq.joints)
    limits = kin.limits_array()
    valid = np.nonzero(((angles >= limits[:, 0]) & (angles <= limits[:, 1])).all(axis=1))[0]
    assert valid.size, "no frame of this sequence is inside every angle limit"
    frame = seq.joints[valid[:1]]
    # a frame inside every limit, with its own bone lengths as reference: unchanged
    clean = kinematic_cleanup(frame, reference=kin.bone_lengths(frame)[0])
    assert np.abs(clean - frame).max() < 1e-4


def test_hands_pushed_out_of_the_torso_keep_bones_and_angles(shared_data) -> None:
    from signgen.core import skeleton as sk
    from signgen.core.torso import keep_hands_out as keep_hands_out_of_torso
    seq = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[0]
    joints = seq.joints.astype(np.float64).copy()
    frames = slice(10, 30)
    # push the right arm back about the shoulder so the hand sits inside the chest
    chest = 0.5 * (joints[:, sk.L_SHOULDER] + joints[:, sk.R_SHOULDER]) + [0.0, -0.6, -0.05]
    joints[frames, sk.RIGHT_HAND] += (chest[frames] - joints[frames, sk.RIGHT_HAND_START])[:, None]
    joints[frames, sk.R_WRIST] = joints[frames, sk.RIGHT_HAND_START]
    before = kals.check(joints)
    assert any(s.rule == "torso" and s.joint.startswith("right_hand") for s in before.spans)
    fixed = keep_hands_out_of_torso(joints)
    after = kals.check(fixed, reference_lengths=kin.reference_bone_lengths(joints))
    assert not [s for s in after.spans if s.rule == "torso"]
    np.testing.assert_allclose(kin.bone_lengths(fixed), kin.bone_lengths(joints), atol=1e-5)
    np.testing.assert_allclose(kin.joint_angles(fixed), kin.joint_angles(joints), atol=1e-3)
    # only arms move: head, neck and shoulders stay where they were
    np.testing.assert_allclose(fixed[:, [sk.NOSE, sk.NECK, sk.L_SHOULDER, sk.R_SHOULDER]],
                               joints[:, [sk.NOSE, sk.NECK, sk.L_SHOULDER, sk.R_SHOULDER]], atol=1e-6)
    clean_frames = ~before.joint_flags.any(axis=1)
    clean_frames[5:35] = False  # the injected frames and their ease in/out
    clean_frames &= ~np.convolve(before.rule_flags("torso").any(axis=1), np.ones(13), "same").astype(bool)
    np.testing.assert_allclose(fixed[clean_frames], joints[clean_frames], atol=1e-6)
    step = np.linalg.norm(np.diff(fixed[:, sk.R_WRIST], axis=0), axis=-1)
    injected_step = np.linalg.norm(np.diff(joints[:, sk.R_WRIST], axis=0), axis=-1)
    assert step.max() <= injected_step.max() + 0.05  # eased: no jump beyond the input's own


def test_generated_sentences_keep_hands_out_of_the_torso() -> None:
    from signgen.model.inference import Generator
    gen = Generator.load()
    for text in ("und nun die wettervorhersage für morgen.", "kleine kinder essen pizza"):
        raw = gen.generate(text, cleanup=False)
        clean = gen.generate(text)
        raw_torso = sum(s.num_frames for s in kals.check(raw.joints).spans if s.rule == "torso")
        clean_torso = sum(s.num_frames for s in kals.check(clean.joints).spans if s.rule == "torso")
        assert clean_torso <= 0.1 * max(raw_torso, 1)
        assert kin.jerk(clean.joints) < 2.0 * kin.jerk(raw.joints)


def _joint_by_joint(joints, reference, limits):
    """The clean-up as it was written first: one joint at a time, parents before children."""
    from signgen.core.skeleton import BONES, NUM_JOINTS, PARENTS, ZERO_LENGTH_LINKS
    from signgen.model.postprocess import _clamp_direction, _unit
    length = {c: float(ref) for (p, c), ref in zip(BONES, reference)}
    out = joints.copy()
    for c in range(NUM_JOINTS):
        p = int(PARENTS[c])
        if p < 0:
            continue
        if (p, c) in ZERO_LENGTH_LINKS:
            out[:, c] = out[:, p] + (joints[:, c] - joints[:, p])
            continue
        direction = joints[:, c] - joints[:, p]
        if c in _HINGES:
            column, g = _HINGES[c]
            direction = _clamp_direction(out[:, p] - out[:, g], direction, *limits[column])
        out[:, c] = out[:, p] + _unit(direction) * length[c]
    return out.astype(np.float32)


def test_level_by_level_walk_equals_the_joint_by_joint_one(shared_data):
    """Batched by skeleton level, the clean-up gives bit-identical joints on real clips and on
    noisy ones (many angles clamped)."""
    from signgen.core.io import load_keypoints
    clips = load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[:3]
    rng = np.random.default_rng(3)
    for seq in clips:
        for noise in (0.0, 0.08):
            joints = seq.joints.astype(np.float64) + rng.normal(0, noise, seq.joints.shape)
            ref = kin.reference_bone_lengths(joints)
            limits = kin.limits_array()
            np.testing.assert_array_equal(kinematic_cleanup(joints),
                                          _joint_by_joint(joints, ref, limits))
