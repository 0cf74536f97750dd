"""NumPy twins of the `so3` conversions that host-side I/O needs (same formulas, same
conventions: Hamilton quaternions (w, x, y, z), counter-clockwise axis-angle).

File readers and writers run before and after the solve, on whole arrays once; calling the
jnp versions there eagerly dispatches and compiles one XLA kernel per operation, which costs
resident memory and start-up time that grow with the file and buy nothing."""

from __future__ import annotations

import numpy as np

from .so3 import _SMALL


def quat_from_axis_angle(omega: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) (w, x, y, z) from axis-angle (..., 3) (rad)."""
    omega = np.asarray(omega, dtype=np.float64)
    th2 = np.sum(omega * omega, -1, keepdims=True)
    small = th2 < _SMALL**2
    th = np.sqrt(np.where(small, 1.0, th2))
    s = np.where(small, 0.5 - th2 / 48, np.sin(th / 2) / th)
    w = np.where(small, 1 - th2 / 8, np.cos(th / 2))
    return np.concatenate([w, s * omega], -1)


def axis_angle_from_quat(q: np.ndarray) -> np.ndarray:
    """Axis-angle (..., 3), angle in [0, pi], from unit quaternions (..., 4) (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)  # w >= 0 -> angle in [0, pi]
    w, v = q[..., :1], q[..., 1:]
    s2 = np.sum(v * v, -1, keepdims=True)
    small = s2 < _SMALL**2
    s = np.sqrt(np.where(small, 1.0, s2))
    with np.errstate(divide="ignore", invalid="ignore"):  # the untaken branch
        k = np.where(small, 2.0 / w - 2.0 * s2 / (3.0 * w**3), 2.0 * np.arctan2(s, w) / s)
    return k * v


def quat_rotate(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotate points p (..., 3) by unit quaternions q (..., 4) (w, x, y, z)."""
    q, p = np.asarray(q, dtype=np.float64), np.asarray(p, dtype=np.float64)
    w, v = q[..., :1], q[..., 1:]
    t = 2 * np.cross(v, p)
    return p + w * t + np.cross(v, t)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit Hamilton quaternions q (n, 4) wxyz."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) (w, x, y, z), w >= 0, from rotation matrices (..., 3, 3) by
    Shepperd's method (the formula of `so3.quat_from_matrix`)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack([
        np.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
        np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0],
                  R[..., 0, 2] + R[..., 2, 0]], -1),
        np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22,
                  R[..., 1, 2] + R[..., 2, 1]], -1),
        np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1],
                  1 - m00 - m11 + m22], -1),
    ], -2)
    diag = np.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    i = np.argmax(diag, -1)
    c = np.take_along_axis(cands, i[..., None, None], -2)[..., 0, :]
    d = np.take_along_axis(diag, i[..., None], -1)
    q = c / (2 * np.sqrt(np.maximum(d, np.finfo(np.float64).tiny)))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)
