"""Rest at both ends: the neutral pose, and takes eased into and out of it (core.rest_pose)."""
from __future__ import annotations

import numpy as np
import pytest

from signgen.core import kals
from signgen.core import kinematics as kin
from signgen.core import rest_pose as rp
from signgen.core import skeleton as sk
from signgen.core.io.skels import read_skels


@pytest.fixture(scope="module")
def phoenix(shared_data):
    return read_skels(shared_data / "phoenix14t_pt50" / "test.skels")


def _lengths(seq) -> np.ndarray:
    return kin.reference_bone_lengths(seq.joints, seq.mask)


def test_neutral_pose_hands_lowered_fingers_relaxed(phoenix):
    pose = rp.neutral_pose(_lengths(phoenix[0]))
    for side in sk.SIDES:
        shoulder, elbow, wrist = sk.ARM_JOINTS[side]
        arm = np.linalg.norm(pose[elbow] - pose[shoulder]) + np.linalg.norm(pose[wrist] - pose[elbow])
        assert pose[wrist, 1] < pose[shoulder, 1] - 0.9 * arm  # hands hang: the arm nearly straight down
    angles = kin.joint_angles(pose[None])[0]
    fingers = [i for i, n in enumerate(kin.ANGLE_NAMES) if "_mcp" in n or "_pip" in n or "_dip" in n]
    assert (angles[fingers] < 40.0).all() and (angles[fingers] > 2.0).all()  # curled, not fists
    assert kals.check(pose[None]).frame_valid.all()


def test_ease_to_rest_ends_at_neutral_no_faster_than_the_take(phoenix):
    for seq in phoenix:
        eased, ends = rp.ease_to_rest(seq.joints)
        # expected: the neutral pose with the take's median bones, shoulders spanning its
        # median shoulder width
        width = np.linalg.norm(seq.joints[:, sk.L_SHOULDER] - seq.joints[:, sk.R_SHOULDER], axis=-1)
        lengths = np.median(kin.bone_lengths(seq.joints), 0)
        span = [i for i, (p, c) in enumerate(sk.BONES) if c in (sk.L_SHOULDER, sk.R_SHOULDER)]
        lengths[span] *= np.median(width) / lengths[span].sum()
        rest = rp.neutral_pose(lengths)
        assert abs(np.linalg.norm(rest[sk.L_SHOULDER] - rest[sk.R_SHOULDER]) - np.median(width)) < 1e-5
        assert eased.shape[0] == seq.num_frames + ends.lead + ends.tail
        np.testing.assert_allclose(eased[ends.lead:ends.lead + seq.num_frames], seq.joints, atol=1e-6)
        assert np.abs(eased[0] - rest).max() < 1e-5 and np.abs(eased[-1] - rest).max() < 1e-5
        own = np.percentile(rp.frame_speeds(seq.joints), 99)
        lead = rp.frame_speeds(eased[:ends.lead + 1])
        tail = rp.frame_speeds(eased[-ends.tail - 1:])
        assert lead.max() <= own + 1e-6 and tail.max() <= own + 1e-6
        # bones keep their length through the easing (each within 5 % of the take's median)
        ref = np.median(kin.bone_lengths(seq.joints), 0)
        for part in (eased[:ends.lead], eased[-ends.tail:]):
            rel = np.abs(kin.bone_lengths(part) / ref - 1)
            assert rel.max() < 0.05 + np.abs(kin.bone_lengths(seq.joints[[0, -1]]) / ref - 1).max()


def test_ease_to_rest_rejects_bad_shapes():
    with pytest.raises(ValueError, match="expected joints"):
        rp.ease_to_rest(np.zeros((5, 12, 3)))
