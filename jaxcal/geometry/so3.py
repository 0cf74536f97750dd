"""SO(3): axis-angle exp/log, unit quaternions (w, x, y, z order), rotation of points.

Conventions: an axis-angle vector omega (rad) rotates counter-clockwise (right-hand rule)
about omega/|omega| by |omega|; R = exp(omega) acts on column vectors, p' = R p.
Quaternions are Hamilton, stored ``quat_wxyz`` = (w, x, y, z), unit norm; q and -q are the
same rotation. Everything is safe at 0 and pi: Taylor series behind `jnp.where`, with the
untaken branch kept finite so reverse-mode gradients are finite too.
"""

from __future__ import annotations

import jax.numpy as jnp

_SMALL = 1e-6  # below this angle (rad) the series branches are used


def _hat(w):
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    z = jnp.zeros_like(wx)
    return jnp.stack(
        [jnp.stack([z, -wz, wy], -1), jnp.stack([wz, z, -wx], -1), jnp.stack([-wy, wx, z], -1)], -2
    )


def hat(w):
    """Skew-symmetric matrix [w]x (..., 3, 3) with hat(w) @ v == cross(w, v)."""
    return _hat(jnp.asarray(w))


def exp(omega):
    """Rotation matrix (..., 3, 3) from axis-angle (..., 3) by Rodrigues' formula."""
    omega = jnp.asarray(omega)
    th2 = jnp.sum(omega * omega, -1)
    small = th2 < _SMALL**2
    th2_safe = jnp.where(small, 1.0, th2)  # safe where: untaken branch finite
    th = jnp.sqrt(th2_safe)
    a = jnp.where(small, 1 - th2 / 6, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24, (1 - jnp.cos(th)) / th2_safe)
    K = _hat(omega)
    eye = jnp.eye(3, dtype=omega.dtype)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def rotate(omega, p):
    """exp(omega) @ p without forming the matrix (..., 3); safe at omega = 0."""
    omega, p = jnp.asarray(omega), jnp.asarray(p)
    th2 = jnp.sum(omega * omega, -1, keepdims=True)
    small = th2 < _SMALL**2
    th2_safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(th2_safe)
    a = jnp.where(small, 1 - th2 / 6, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24, (1 - jnp.cos(th)) / th2_safe)
    c = jnp.cross(omega, p)
    return p + a * c + b * jnp.cross(omega, c)


def quat_from_axis_angle(omega):
    """Unit quaternion (w, x, y, z) from axis-angle (..., 3)."""
    omega = jnp.asarray(omega)
    th2 = jnp.sum(omega * omega, -1, keepdims=True)
    small = th2 < _SMALL**2
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    s = jnp.where(small, 0.5 - th2 / 48, jnp.sin(th / 2) / th)
    w = jnp.where(small, 1 - th2 / 8, jnp.cos(th / 2))
    return jnp.concatenate([w, s * omega], -1)


def axis_angle_from_quat(q):
    """Axis-angle (..., 3) with angle in [0, pi] from a unit quaternion (w, x, y, z)."""
    q = jnp.asarray(q)
    q = jnp.where(q[..., :1] < 0, -q, q)  # w >= 0 -> angle in [0, pi]
    w, v = q[..., :1], q[..., 1:]
    s2 = jnp.sum(v * v, -1, keepdims=True)
    small = s2 < _SMALL**2
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    # angle = 2 atan2(s, w): stable near 0 and near pi (w -> 0).
    k = jnp.where(small, 2.0 / w - 2.0 * s2 / (3.0 * w**3), 2.0 * jnp.arctan2(s, w) / s)
    return k * v


def matrix_from_quat(q):
    """Rotation matrix (..., 3, 3) from unit quaternion (w, x, y, z)."""
    q = jnp.asarray(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_from_matrix(R):
    """Unit quaternion (w, x, y, z), w >= 0, from a rotation matrix (Shepperd's method:
    picks the largest of w, x, y, z to divide by, so it is stable at every angle)."""
    R = jnp.asarray(R)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                       R[..., 1, 0] - R[..., 0, 1]], -1),
            jnp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22,
                       R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
            jnp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0],
                       1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1]], -1),
            jnp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0],
                       R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )
    diag = jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    i = jnp.argmax(diag, -1)
    c = jnp.take_along_axis(cands, i[..., None, None], -2)[..., 0, :]
    d = jnp.take_along_axis(diag, i[..., None], -1)
    q = c / (2 * jnp.sqrt(jnp.maximum(d, jnp.finfo(R.dtype).tiny)))
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return jnp.where(q[..., :1] < 0, -q, q)


def log(R):
    """Axis-angle (..., 3) from a rotation matrix, via the quaternion (stable at 0 and pi)."""
    return axis_angle_from_quat(quat_from_matrix(R))


def quat_multiply(q1, q2):
    """Hamilton product q1 * q2 (rotation q2 first, then q1)."""
    q1, q2 = jnp.asarray(q1), jnp.asarray(q2)
    w1, x1, y1, z1 = (q1[..., i] for i in range(4))
    w2, x2, y2, z2 = (q2[..., i] for i in range(4))
    return jnp.stack(
        [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1
    )


def quat_rotate(q, p):
    """Rotate points p (..., 3) by unit quaternion q (w, x, y, z)."""
    q, p = jnp.asarray(q), jnp.asarray(p)
    w, v = q[..., :1], q[..., 1:]
    t = 2 * jnp.cross(v, p)
    return p + w * t + jnp.cross(v, t)
