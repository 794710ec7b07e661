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
