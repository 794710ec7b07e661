"""The torch KALS losses measure exactly what core/kinematics.py measures, on real data."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from signgen.core import kinematics as kin
from signgen.core.io.skels import read_skels
from signgen.model import kals_torch as kt


@pytest.fixture(scope="module")
def phoenix(shared_data):
    seqs = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")
    assert seqs, "no PHOENIX dev sequences"
    return seqs


def test_bone_lengths_and_reference_match_numpy(phoenix) -> None:
    for seq in phoenix[:3]:
        j = seq.joints.astype(np.float64)
        ours = kt.bone_lengths(torch.from_numpy(j)).numpy()
        np.testing.assert_allclose(ours, kin.bone_lengths(j), atol=1e-7)
        mask = seq.mask.copy()
        mask[::7, 30:] = False  # some unseen right-hand frames
        ref = kt.reference_bone_lengths(torch.from_numpy(j)[None], torch.from_numpy(mask)[None])
        np.testing.assert_allclose(ref[0].numpy(), kin.reference_bone_lengths(j, mask),
                                   atol=1e-7, equal_nan=True)


def test_joint_angles_match_numpy_in_order(phoenix) -> None:
    for seq in phoenix:
        j = seq.joints.astype(np.float64)
        ours = kt.joint_angles(torch.from_numpy(j)).numpy()
        assert ours.shape == (len(j), len(kin.ANGLE_NAMES))
        np.testing.assert_allclose(ours, kin.joint_angles(j), atol=1e-5)


def test_symmetry_error_matches_numpy(phoenix) -> None:
    j = phoenix[0].joints.astype(np.float64)
    np.testing.assert_allclose(kt.symmetry_error(torch.from_numpy(j)).numpy(),
                               kin.symmetry_error(j), atol=1e-9)


def test_angle_loss_is_zero_inside_limits_and_counts_excess(phoenix) -> None:
    j = torch.from_numpy(phoenix[1].joints.astype(np.float64))
    angles = kin.joint_angles(j.numpy())
    wide = torch.tensor(np.stack([angles.min(0) - 1, angles.max(0) + 1], axis=1))
    assert float(kt.angle_loss(j, wide)) == 0.0
    # tighten the left elbow limit: the loss is the mean squared excess in radians
    tight = wide.clone()
    tight[0, 1] = float(np.median(angles[:, 0]))
    excess = np.maximum(angles[:, 0] - tight[0, 1].item(), 0.0)
    expected = np.mean(np.deg2rad(excess) ** 2)
    assert abs(float(kt.angle_loss(j, tight)) - expected) < 1e-9


def test_bone_loss_zero_on_rigid_scaled_pose_and_gradients_finite(phoenix) -> None:
    j = torch.from_numpy(phoenix[2].joints[:20].astype(np.float64))
    ref = kt.bone_lengths(j[:1]).expand(1, -1)  # first frame as the reference
    pose = j[:1].repeat(20, 1, 1)[None]          # the same pose held still
    assert float(kt.bone_loss(pose, ref)) < 1e-12
    stretched = pose.clone().requires_grad_(True)
    parts = kt.kals_loss(stretched * 1.1, ref, kt.default_limits().double(),
                         torch.tensor([True]))
    assert float(parts["bone"]) > 0
    parts["total"].backward()
    assert torch.isfinite(stretched.grad).all()


def test_symmetry_loss_is_gated_by_text_flag(phoenix) -> None:
    j = torch.from_numpy(phoenix[0].joints.astype(np.float64))[None]
    on = float(kt.symmetry_loss(j, torch.tensor([True])))
    off = float(kt.symmetry_loss(j, torch.tensor([False])))
    assert on > 0 and off == 0.0
    mirrored = torch.from_numpy(kin.symmetry_error(j[0].numpy()))
    # each left/right pair counted once: 0.5 * sum over joints of the squared distances
    assert abs(on - float((0.5 * mirrored ** 2).sum(-1).mean())) < 1e-9
