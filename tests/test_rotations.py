"""core.rotations: the shared rotation helpers (one definition for rigs/, planner/, app/)."""
from __future__ import annotations

import numpy as np

from signgen.core.rotations import continuous_quaternions, rotation_between


def _random_units(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_rotation_between_turns_a_onto_b_including_opposite_and_equal():
    rng = np.random.default_rng(1)
    a = _random_units(rng, 500)
    b = np.concatenate([_random_units(rng, 498), -a[498:499], a[499:500]])
    r = rotation_between(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, a), b, atol=1e-12)
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    # minimal: the axis is perpendicular to both (no twist about a)
    axis = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    np.testing.assert_allclose(np.sum(axis[:498] * a[:498], axis=1), 0.0, atol=1e-9)
    np.testing.assert_allclose(rotation_between(np.zeros(3), a[0]), np.eye(3))  # no direction


def test_continuous_quaternions_removes_sign_flips_without_changing_rotations():
    rng = np.random.default_rng(2)
    smooth = np.cumsum(rng.normal(scale=0.05, size=(2, 60, 4)), axis=1) + [1.0, 0, 0, 0]
    unit = smooth / np.linalg.norm(smooth, axis=-1, keepdims=True)
    flips = rng.choice([-1.0, 1.0], size=(2, 60, 1))
    flips[:, 0] = -1.0  # the first frame too
    got = continuous_quaternions(3.0 * unit * flips)  # not unit length either
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0)
    assert (got[:, 0, 0] >= 0).all()
    assert (np.sum(got[:, 1:] * got[:, :-1], axis=-1) > 0).all()
    np.testing.assert_allclose(np.abs(np.sum(got * unit, axis=-1)), 1.0)  # same rotations
