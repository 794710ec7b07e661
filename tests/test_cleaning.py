"""core.cleaning on hand-made cases (known answers) and on real PHOENIX motion."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core.cleaning import (FILLED_CONFIDENCE_FACTOR, fill_gaps, normalise, resample,
                                   smooth)
from signgen.core.io.skels import read_skels
from signgen.core.kinematics import jerk
from signgen.core.sequence import KeypointError, KeypointSequence
from signgen.core.skeleton import JOINT_NAMES, L_SHOULDER, NECK, R_SHOULDER


def _linear(frames: int = 30, fps: float = 25.0) -> KeypointSequence:
    """Every joint moves on a straight line: joint j at (j + t, 2t, -t) (exactly interpolable)."""
    t = np.arange(frames, dtype=np.float64)[:, None]
    joints = np.zeros((frames, 50, 3))
    joints[..., 0] = np.arange(50)[None, :] + t
    joints[..., 1] = 2 * t
    joints[..., 2] = -t
    return KeypointSequence(joints=joints, fps=fps)


def test_fill_short_gap_linearly_and_report_long_ones() -> None:
    seq = _linear()
    expected = seq.joints.copy()
    conf = seq.confidence.copy()
    conf[3:6, 10] = 0.0     # 3 frames: filled
    conf[8:21, 11] = 0.0    # 13 frames: too long
    conf[0:2, 12] = 0.0     # at the start: nothing to interpolate from
    conf[27:, 13] = 0.0     # at the end
    joints = seq.joints.copy()
    joints[conf == 0] = 123.0  # placeholders must not leak into the result
    filled, report = fill_gaps(seq.copy(joints=joints, confidence=conf), max_gap_frames=10)
    np.testing.assert_allclose(filled.joints[3:6, 10], expected[3:6, 10], atol=1e-5)
    assert (filled.confidence[3:6, 10] == FILLED_CONFIDENCE_FACTOR).all()
    assert (filled.confidence[8:21, 11] == 0).all()
    gaps = {(g.joint, g.start, g.end, g.reason) for g in report.gaps}
    assert gaps == {(JOINT_NAMES[10], 3, 5, "filled"), (JOINT_NAMES[11], 8, 20, "long"),
                    (JOINT_NAMES[12], 0, 1, "edge"), (JOINT_NAMES[13], 27, 29, "edge")}
    assert [g.length for g in report.long_gaps if g.reason == "long"] == [13]
    assert len(report.filled) == 1 and "1 gaps filled" in report.summary()


def test_fill_gap_boundary_and_zero() -> None:
    seq = _linear()
    conf = seq.confidence.copy()
    conf[5:15, 20] = 0.0  # exactly 10 frames
    _, report = fill_gaps(seq.copy(confidence=conf), max_gap_frames=10)
    assert report.gaps[0].filled
    _, report = fill_gaps(seq.copy(confidence=conf), max_gap_frames=9)
    assert not report.gaps[0].filled and report.gaps[0].reason == "long"
    with pytest.raises(ValueError):
        fill_gaps(seq, max_gap_frames=-1)


def test_resample_linear_motion_is_exact() -> None:
    seq = _linear(frames=49, fps=50.0)  # 0.96 s
    out = resample(seq, 25.0)
    assert out.fps == 25.0 and out.num_frames == 25
    np.testing.assert_allclose(out.joints, seq.joints[::2], atol=1e-5)
    seq24 = _linear(frames=49, fps=24.0)  # 2.0 s
    out = resample(seq24, 25.0)
    assert out.num_frames == 51
    t_source = np.arange(51) * 24.0 / 25.0  # fractional source frame of each output frame
    np.testing.assert_allclose(out.joints[:, 7, 0], 7 + t_source, atol=1e-4)
    assert out.meta["resampled_from_fps"] == 24.0


def test_resample_masks_conservatively() -> None:
    seq = _linear(frames=49, fps=24.0)
    conf = seq.confidence.copy()
    conf[10, 30] = 0.0
    out = resample(seq.copy(confidence=conf), 25.0)
    source = np.arange(out.num_frames) * 24.0 / 25.0
    touches = (np.floor(source) == 10) | ((np.ceil(source) == 10) & (source % 1 > 1e-6))
    assert (out.confidence[touches, 30] == 0).all() and touches.sum() >= 1
    assert (out.confidence[~touches, 30] == 1).all()
    assert (out.joints[touches, 30] == 0).all()


def test_normalise_is_invariant_to_position_scale_and_yaw(shared_data: Path) -> None:
    seq = read_skels(shared_data / "phoenix14t_pt50" / "train", normalise=False)[2]
    base = normalise(seq)
    angle = np.radians(35.0)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    moved = seq.copy(joints=(seq.joints @ rot.T) * 3.7 + np.array([5.0, -2.0, 1.0]))
    again = normalise(moved)
    np.testing.assert_allclose(again.joints, base.joints, atol=1e-4)
    assert np.abs(base.joints[:, NECK]).max() < 1e-6
    width = np.linalg.norm(base.joints[:, L_SHOULDER] - base.joints[:, R_SHOULDER], axis=-1)
    assert np.median(width) == pytest.approx(1.0, abs=1e-5)
    across = base.joints[:, L_SHOULDER] - base.joints[:, R_SHOULDER]
    assert np.abs(np.mean(across[:, 2] / width)) < 1e-4 and (across[:, 0] > 0).all()
    np.testing.assert_allclose(normalise(base).joints, base.joints, atol=1e-5)  # idempotent


def test_normalise_needs_shoulders() -> None:
    seq = _linear()
    conf = seq.confidence.copy()
    conf[:, L_SHOULDER] = 0
    with pytest.raises(KeypointError, match="shoulders"):
        normalise(seq.copy(confidence=conf))
    conf[:, NECK] = 0
    with pytest.raises(KeypointError, match="neck"):
        normalise(seq.copy(confidence=conf))


def test_smooth_keeps_polynomials_and_reduces_noise(shared_data: Path) -> None:
    t = np.arange(40, dtype=np.float64)
    quadratic = np.zeros((40, 50, 3))
    quadratic[..., 0] = (0.01 * t ** 2 - 0.3 * t)[:, None]
    seq = KeypointSequence(joints=quadratic)
    np.testing.assert_allclose(smooth(seq).joints, seq.joints, atol=1e-4)
    real = read_skels(shared_data / "phoenix14t_pt50" / "dev")[1]
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 0.02, real.joints.shape).astype(np.float32)
    noisy = real.copy(joints=real.joints + noise)
    assert jerk(smooth(noisy).joints) < 0.5 * jerk(noisy.joints)
    with pytest.raises(ValueError):
        smooth(seq, window=4)


def test_smooth_does_not_cross_gaps() -> None:
    seq = _linear(frames=20)
    joints = seq.joints.copy()
    conf = seq.confidence.copy()
    conf[8:10, 4] = 0
    joints[8:10, 4] = 1000.0
    out = smooth(seq.copy(joints=joints, confidence=conf))
    assert np.abs(out.joints[:8, 4] - seq.joints[:8, 4]).max() < 1e-3  # linear: unchanged
    assert (out.joints[8:10, 4] == 1000.0).all()


@pytest.mark.parametrize("window,polyorder,length", [(5, 2, 40), (7, 3, 7), (5, 2, 5), (9, 2, 23)])
def test_numpy_savgol_matches_scipy(window: int, polyorder: int, length: int) -> None:
    """Blender has no scipy: the numpy fallback must give scipy's numbers."""
    from scipy.signal import savgol_filter

    from signgen.core.cleaning import _savgol_numpy

    values = np.random.default_rng(window + length).normal(size=(length, 3))
    np.testing.assert_allclose(_savgol_numpy(values, window, polyorder),
                               savgol_filter(values, window, polyorder, axis=0), atol=1e-10)
