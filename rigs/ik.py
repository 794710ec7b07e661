"""Small pure-numpy rotation helpers for the retargeter: frames, quaternions, two-bone IK."""
from __future__ import annotations

import numpy as np

from ..core.rotations import (axis_angle_matrix, continuous_quaternions, cross, norm,
                              rotation_between, unit)


__all__ = ["unit", "frame", "rotation_between", "axis_angle_matrix", "scale_rotation",
           "matrix_to_quaternion", "quaternion_to_matrix", "continuous_quaternions",
           "two_bone_ik", "matrix_to_euler_xyz", "euler_xyz_to_matrix", "rotation_angle", "slerp"]


def frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """(..., 3, 3) right-handed orthonormal frame with columns (primary, secondary made
    orthogonal to it, their cross product)."""
    a = unit(primary)
    b = np.asarray(secondary, dtype=np.float64)
    b = unit(b - np.sum(b * a, axis=-1, keepdims=True) * a)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape) + (3,))
    out[..., 0], out[..., 1], out[..., 2] = a, b, cross(a, b)
    return out


def rotation_angle(r: np.ndarray) -> np.ndarray:
    """(...) rotation angle in radians of (..., 3, 3) rotation matrices."""
    tr = np.trace(r, axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def scale_rotation(r: np.ndarray, factor: float | np.ndarray, max_angle: float | None = None
                   ) -> np.ndarray:
    """The rotation about the same axis by `factor` times the angle (then clamped)."""
    q = matrix_to_quaternion(r)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    angle = 2.0 * np.arctan2(norm(q[..., 1:]), q[..., 0])
    axis = unit(q[..., 1:])
    new = angle * factor
    if max_angle is not None:
        new = np.minimum(new, max_angle)
    return axis_angle_matrix(axis, new)


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """(..., 4) unit wxyz quaternions of (..., 3, 3) rotation matrices (Shepperd's method).

    Row k of the symmetric matrix K = [[1+tr, a, b, c], [a, 1+2 m00-tr, d, e], ...] is
    4 q_k q, so the row with the largest diagonal (|q_k| largest: the well-conditioned case),
    normalised, is q with q_k > 0."""
    m = np.asarray(m, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    k00 = 1.0 + m00 + m11 + m22
    k11 = 1.0 + m00 - m11 - m22
    k22 = 1.0 + m11 - m00 - m22
    k33 = 1.0 + m22 - m00 - m11
    a, b, c = m21 - m12, m02 - m20, m10 - m01
    d, e, f = m01 + m10, m02 + m20, m12 + m21
    # Shepperd: the w case unless a diagonal element beats the trace; among the diagonal
    # the first largest.
    use_w = k00 > np.maximum(np.maximum(k11, k22), k33)
    use_x = ~use_w & (k11 >= k22) & (k11 >= k33)
    use_y = ~use_w & ~use_x & (k22 >= k33)

    def pick(w: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        return np.where(use_w, w, np.where(use_x, x, np.where(use_y, y, z)))

    q = np.stack([pick(k00, a, b, c), pick(a, k11, d, e), pick(b, d, k22, f),
                  pick(c, e, f, k33)], axis=-1)
    return unit(q)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    q = unit(np.asarray(q, dtype=np.float64))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def two_bone_ik(root: np.ndarray, target: np.ndarray, pole: np.ndarray, l1: float, l2: float,
                min_reach: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-bone IK over frames: (elbow, reached wrist), each (T, 3).

    The chain root -> elbow (l1) -> wrist (l2) reaches `target` (clamped to the reachable
    shell) with the elbow in the plane of root, target and `pole` on the pole's side, so the
    elbow never flips to the other side of the arm. `min_reach` (a fraction of l1 + l2) keeps
    the wrist that far from the root: an elbow folded tighter than a human's (~145 deg) makes
    the bend plane jump with every small move of a target next to the shoulder."""
    root, target, pole = (np.asarray(a, dtype=np.float64) for a in (root, target, pole))
    to_target = target - root
    d = np.linalg.norm(to_target, axis=-1)
    d = np.clip(d, max(abs(l1 - l2) + 1e-6, min_reach * (l1 + l2)), (l1 + l2) * 0.99999)
    x = unit(to_target)
    p = pole - root
    y = p - np.sum(p * x, axis=-1, keepdims=True) * x
    weak = np.linalg.norm(y, axis=-1) < 1e-6
    if weak.any():  # pole on the line: any perpendicular, stable over frames
        alt = np.cross(x[weak], np.array([0.0, 0.0, 1.0]))
        alt[np.linalg.norm(alt, axis=-1) < 1e-6] = np.array([1.0, 0.0, 0.0])
        y[weak] = alt
    y = unit(y)
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    elbow = root + a[..., None] * x + h[..., None] * y
    wrist = root + d[..., None] * x
    return elbow, wrist


def matrix_to_euler_xyz(m: np.ndarray) -> np.ndarray:
    """(..., 3) Blender 'XYZ' Euler angles (R = Rz @ Ry @ Rx) of rotation matrices."""
    m = np.asarray(m, dtype=np.float64)
    y = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    x = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    z = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    return np.stack([x, y, z], axis=-1)


def euler_xyz_to_matrix(e: np.ndarray) -> np.ndarray:
    e = np.asarray(e, dtype=np.float64)
    ex = np.zeros(e.shape[:-1] + (3,))
    rx = axis_angle_matrix(ex + [1.0, 0, 0], e[..., 0])
    ry = axis_angle_matrix(ex + [0, 1.0, 0], e[..., 1])
    rz = axis_angle_matrix(ex + [0, 0, 1.0], e[..., 2])
    return rz @ ry @ rx


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray, shorter: bool = True) -> np.ndarray:
    """(..., 4) spherical interpolation of unit wxyz quaternions, t (...) in [0, 1], along the
    shorter arc (so an interpolated gap never turns the long way round); shorter=False: from
    q0 to q1 as given (the caller has chosen q1's sign, e.g. one arc for a whole gap)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    if shorter:
        q1 = np.where(dot < 0, -q1, q1)
        dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    s = np.sin(angle)
    near = s < 1e-6
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * angle) / np.where(near, 1.0, s))
    w1 = np.where(near, t, np.sin(t * angle) / np.where(near, 1.0, s))
    return unit(w0 * q0 + w1 * q1)
