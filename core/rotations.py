"""Rotation helpers every floor shares (pure numpy): fast (..., 3) vector arithmetic, the
smallest rotation between two directions, axis-angle matrices, and quaternion sign continuity.

Quaternions are (w, x, y, z), Blender's order.
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-9


def unit(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors scaled to length 1 (zero vectors stay zero)."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.maximum(norm(v)[..., None], _EPS)


# np.cross / np.linalg.norm cost ~20-40 us of argument handling per call on small arrays;
# these do the same arithmetic on (..., 3) vectors in a few ufunc calls.
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])   # index arrays built once


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3) cross product of broadcastable (..., 3) arrays."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    # `take` with prebuilt indices: half the cost of list fancy-indexing on small arrays
    return a.take(_NEXT, -1) * b.take(_AFTER, -1) - a.take(_AFTER, -1) * b.take(_NEXT, -1)


def norm(v: np.ndarray) -> np.ndarray:
    """(...) Euclidean length over the last axis."""
    v = np.asarray(v, dtype=np.float64)
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def times_constant(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """a @ c for per-frame matrices a (..., T, n, m) and per-row constants c (..., 1, m, k) or
    (m, k): the frames folded into the rows of one product per constant. Bit-identical to
    a @ c; numpy would call BLAS once per frame (~90 ns and a lock each) instead."""
    a = np.asarray(a, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    *lead, frames, n, m = a.shape
    k = c.shape[-1]
    if c.ndim == 2:
        return (a.reshape(-1, m) @ c).reshape(a.shape[:-1] + (k,))
    if c.shape[-3] != 1 or tuple(c.shape[:-3]) != tuple(lead):
        return a @ c
    return (a.reshape(tuple(lead) + (frames * n, m)) @ c.reshape(tuple(lead) + (m, k))
            ).reshape(tuple(lead) + (frames, n, k))


def times_frames(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for stacks of small per-frame matrices (..., n, m) @ (..., m, k). numpy hands
    each pair to BLAS (~90 ns and a lock each); a copy of `a` with a stride BLAS cannot take
    sends the whole stack through numpy's own loop instead: 2-4x faster from ~50 pairs, the
    same products to the last bit or two (BLAS fuses multiply-adds)."""
    a = np.asarray(a, dtype=np.float64)
    buffer = np.empty(a.shape[:-1] + (2 * a.shape[-1],))
    strided = buffer[..., ::2]
    strided[...] = a
    return np.matmul(strided, b)


# skew(v) = v @ _SKEW (flattened 3x3): [v]x in one product
_SKEW = np.zeros((3, 3, 3))
_SKEW[0, 2, 1] = _SKEW[1, 0, 2] = _SKEW[2, 1, 0] = 1.0
_SKEW[0, 1, 2] = _SKEW[1, 2, 0] = _SKEW[2, 0, 1] = -1.0
_SKEW = _SKEW.reshape(3, 9)
_EYE9 = np.eye(3).reshape(9)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) minimal rotation taking unit directions a to b (any shape (..., 3));
    for opposite vectors it turns 180 degrees about an axis perpendicular to a."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    length_a, length_b = norm(a), norm(b)
    a = a / np.maximum(length_a, _EPS)[..., None]
    b = b / np.maximum(length_b, _EPS)[..., None]
    a, b = np.broadcast_arrays(a, b)
    v = cross(a, b)
    c = np.einsum("...i,...i->...", a, b)
    # Rodrigues with sin = |v|, cos = c: R = c I + [v]x + v v^T / (1 + c), no trigonometry;
    # near-opposite directions (1 + c small) take the axis-angle route below.
    h = 1.0 / np.maximum(1.0 + c, 0.1)
    out = v @ _SKEW
    out += c[..., None] * _EYE9
    out = out.reshape(v.shape[:-1] + (3, 3))
    out += (h[..., None] * v)[..., :, None] * v[..., None, :]
    far = c < -0.9
    # A zero vector (coincident keypoints: 2-D footage, detector collapse) has no direction:
    # no turn rather than a singular matrix (unit() leaves it shorter than 0.5).
    degenerate = (length_a < 0.5 * _EPS) | (length_b < 0.5 * _EPS)
    far &= ~degenerate
    if far.any():
        out[far] = _rotation_between_axis_angle(a[far], b[far])
    if degenerate.any():
        out[degenerate] = np.eye(3)
    return out


def _rotation_between_axis_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`rotation_between` for (N, 3) unit vectors by axis and angle (robust near opposite)."""
    v = cross(a, b)
    c = np.sum(a * b, axis=-1)
    s = norm(v)
    # Axis: v / |v|, or any perpendicular when a ~ -b.
    perp = cross(a, np.array([1.0, 0.0, 0.0]))
    small = norm(perp) < 1e-6
    perp[small] = cross(a[small], np.array([0.0, 1.0, 0.0]))
    axis = np.where((s > 1e-9)[..., None], v / np.maximum(s, 1e-12)[..., None], unit(perp))
    return axis_angle_matrix(axis, np.arctan2(s, c))


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(..., 3, 3) Rodrigues rotation for unit axes (..., 3) and angles (...) in radians."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    t = 1 - c
    m = np.empty(axis.shape[:-1] + (3, 3))
    m[..., 0, 0] = c + x * x * t
    m[..., 0, 1] = x * y * t - z * s
    m[..., 0, 2] = x * z * t + y * s
    m[..., 1, 0] = y * x * t + z * s
    m[..., 1, 1] = c + y * y * t
    m[..., 1, 2] = y * z * t - x * s
    m[..., 2, 0] = z * x * t - y * s
    m[..., 2, 1] = z * y * t + x * s
    m[..., 2, 2] = c + z * z * t
    return m


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """(..., T, 4) quaternions normalised and sign-flipped so neighbouring frames lie in one
    hemisphere (no 360 degree spins when Blender interpolates keys); the first frame has
    w >= 0. Leading axes (e.g. bones) are independent; zero quaternions stay zero."""
    q = np.array(q, dtype=np.float64)
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    q /= np.where(norms > 0, norms, 1.0)
    q[..., 0, :] *= np.where(q[..., 0, :1] < 0, -1.0, 1.0)
    # Flipping a frame flips its dot with both neighbours, so the running product of the raw
    # neighbour signs says which frames to flip.
    step = np.where(np.einsum("...i,...i->...", q[..., 1:, :], q[..., :-1, :]) < 0, -1.0, 1.0)
    q[..., 1:, :] *= np.cumprod(step, axis=-1)[..., None]
    return q
