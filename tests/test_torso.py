"""core.torso: the one definition of hands out of the torso (a rigid forward arm swing), used by
the generator's clean-up and the planner's in-betweens."""
from __future__ import annotations

import numpy as np

from signgen.core import kals, torso
from signgen.core import kinematics as kin
from signgen.core import skeleton as sk
from signgen.core.io.skels import read_skels


def _hand_in_chest(shared_data, frames: slice) -> np.ndarray:
    """A real PHOENIX pose with the right hand pushed into the chest over `frames`."""
    joints = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")[0].joints.astype(np.float64)
    chest = 0.5 * (joints[:, sk.L_SHOULDER] + joints[:, sk.R_SHOULDER]) + [0.0, -0.6, -0.05]
    joints[frames, sk.RIGHT_HAND] += (chest[frames] - joints[frames, sk.RIGHT_HAND_START])[:, None]
    joints[frames, sk.R_WRIST] = joints[frames, sk.RIGHT_HAND_START]
    return joints


def test_a_bump_clears_the_hand_and_moves_only_that_arm_rigidly(shared_data):
    inbetween = _hand_in_chest(shared_data, slice(3, 9))[:12]  # through the chest mid-way
    margin = torso.default_margin()
    assert torso.hand_inside(inbetween, "right", margin)[3:9].all()
    cleared = torso.clear_with_bump(inbetween, "right", margin)
    assert not torso.hand_inside(cleared, "right", margin).any()
    np.testing.assert_allclose(kin.bone_lengths(cleared), kin.bone_lengths(inbetween), atol=1e-9)
    np.testing.assert_allclose(kin.joint_angles(cleared), kin.joint_angles(inbetween), atol=1e-6)
    still = np.setdiff1d(np.arange(sk.NUM_JOINTS), torso.arm_joints("right"))
    np.testing.assert_array_equal(cleared[:, still], inbetween[:, still])
    # one half-sine bump: strongest mid-way, fading towards the fixed poses at both ends
    def upper_arm(j):
        v = j[:, sk.R_ELBOW] - j[:, sk.R_SHOULDER]
        return v / np.linalg.norm(v, axis=-1, keepdims=True)
    swing = np.arccos(np.clip(np.sum(upper_arm(cleared) * upper_arm(inbetween), -1), -1, 1))
    t = np.arange(1, 13) / 13
    np.testing.assert_allclose(swing / swing.max(), np.sin(np.pi * t) / np.sin(np.pi * t).max(),
                               atol=0.04)  # 0.028: the upper arm is not square to the axis


def test_excused_joints_may_stay_inside(shared_data):
    inbetween = _hand_in_chest(shared_data, slice(0, 12))[:12]
    margin = torso.default_margin()
    excused = np.ones(sk.HAND_SIZE, bool)  # both end poses already have the hand there
    assert not torso.hand_inside(inbetween, "right", margin, excused).any()
    assert torso.clear_with_bump(inbetween, "right", margin, excused) is inbetween
    assert not torso.needed_swing(inbetween, "right", margin, excused).any()


def test_per_frame_swing_is_eased_and_never_below_the_need(shared_data):
    joints = _hand_in_chest(shared_data, slice(5, 12))  # the clip's own hand dips at 19-26
    margin = torso.default_margin()
    needed = torso.needed_swing(joints, "right", margin)
    assert (needed[5:12] > 0).all() and not needed[:5].any() and not needed[12:19].any()
    eased = torso.ease_in_out(needed)
    assert (eased >= needed).all()
    assert np.abs(np.diff(eased)).max() < 0.5 * needed.max()  # no pop in or out
    fixed = torso.keep_hands_out(joints)
    assert not [s for s in kals.check(fixed).spans if s.rule == "torso"]
