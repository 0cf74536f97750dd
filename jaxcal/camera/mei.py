"""Mei's unified omnidirectional model (C. Mei, P. Rives 2007), as OpenCV's omnidir module
(``cv2.omnidir.projectPoints``) defines it: MEI, parameters xi, fx, fy, cx, cy, k1, k2, p1, p2.

A camera-frame point P goes to the unit sphere, P_s = P / |P|, is projected from a centre
shifted by xi along the axis, m = P_s,xy / (P_s,z + xi), distorted on that plane by OpenCV's
radial-tangential terms (k1, k2, p1, p2, exactly as OPENCV), and u = fx m_d,x + cx,
v = fy m_d,y + cy. OpenCV's K has a skew s = K[0, 1] (cv2.omnidir.calibrate estimates it unless
CALIB_FIX_SKEW); MEI does not model it (s = 0), as OPENCV_FISHEYE leaves out cv2.fisheye's
alpha. D = (k1, k2, p1, p2) in OpenCV's order; pixels in OpenCV's convention when the parameters
come from OpenCV (top-left pixel centre at (0, 0)).

Domain: P_s,z > -w with w = xi for xi <= 1 and 1 / xi for xi > 1 (beyond that the sphere
projection folds); with xi > 0.18 it reaches past 100 degrees off-axis. cam_from_img returns unit
rays: the distortion is inverted by Newton, then m lifts to the sphere in closed form,
P_s = (eta m, eta - xi), eta = (xi + sqrt(1 + (1 - xi^2) |m|^2)) / (1 + |m|^2).
"""

import jax.numpy as jnp

from ._project import invert_2d, safe_sqrt
from ._registry import CameraModel, register_model
from .opencv import _opencv as _radtan  # the same radial-tangential terms as omnidir

PARAMS = ("xi", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")


def _fold(xi):
    """w: the model is valid where P_s,z > -w."""
    return jnp.where(xi > 1, 1.0 / jnp.where(xi > 1, xi, 1.0), xi)


def _project(params, p):
    xi, f, c, extra = params[0], params[1:3], params[3:5], params[5:9]
    n2 = jnp.sum(p * p)
    nonzero = n2 > jnp.finfo(p.dtype).tiny
    n = jnp.sqrt(jnp.where(nonzero, n2, 1.0))  # safe where
    zs = p[2] / n
    den = zs + xi
    valid = nonzero & (zs > -_fold(xi)) & (den > jnp.finfo(p.dtype).eps)
    den_safe = jnp.where(valid, den, 1.0)  # safe where: the branch not taken stays finite
    m = p[:2] / n / den_safe
    return f * _radtan(extra, m) + c, valid


def _unproject(params, uv):
    xi, f, c, extra = params[0], params[1:3], params[3:5], params[5:9]
    md = (uv - c) / f
    m = invert_2d(lambda xy, k: _radtan(k, xy), md, md, extra)
    r2 = jnp.sum(m * m)
    eta = (xi + safe_sqrt(jnp.maximum(1.0 + (1.0 - xi * xi) * r2, 0.0))) / (1.0 + r2)
    v = jnp.concatenate([eta * m, (eta - xi)[None]])
    return v / jnp.sqrt(jnp.sum(v * v))


def _initial(width, height, focal_px):
    """xi = 1 (OpenCV omnidir's start), focal `focal_px`, centre, no distortion."""
    return [1.0, focal_px, focal_px, width / 2.0, height / 2.0, 0.0, 0.0, 0.0, 0.0]


MEI = register_model(
    CameraModel(
        name="MEI", param_names=PARAMS, project=_project, unproject=_unproject, ray_kind="unit",
        beyond_hemisphere=True, focal_names=("fx", "fy"), principal_point_names=("cx", "cy"),
        doc=__doc__, initial=_initial, source="OpenCV",
    )
)
