"""Fisheye models (COLMAP OPENCV_FISHEYE, SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE,
THIN_PRISM_FISHEYE, RAD_TAN_THIN_PRISM_FISHEYE, SIMPLE_FISHEYE, FISHEYE).

All work on the "fisheye plane": a camera-frame point P at angle theta = atan2(|P_xy|, P_z) off
the axis maps to (uu, vv) = P_xy * theta / |P_xy| (so |(uu, vv)| = theta in rad), the model's
distortion acts on (uu, vv), then u = fx * uu_d + cx. Since theta comes from atan2, points at
and beyond 90 degrees project (180-degree and wider lenses); COLMAP computes theta = atan(x/z)
and stops at z > 0, and agrees with these models wherever it is defined.

cam_from_img returns unit rays (x, y, z) = (sin(theta) (uu, vv) / theta, cos(theta)); pycolmap's
``Camera.cam_from_img`` returns ray[:2] / ray[2] (front hemisphere only) and its
``cam_ray_from_img`` the ray itself.

OPENCV_FISHEYE is the Kannala-Brandt model of ``cv2.fisheye.projectPoints`` (theta_d = theta
(1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)), same parameter order as OpenCV's K, D
(OpenCV's skew ``alpha`` is not modelled; it is 0 unless CALIB_FIX_SKEW is off).
"""

import jax.numpy as jnp

from ._project import fisheye_model
from ._registry import register_model


def _kb(extra, uu):
    """theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8), on (uu, vv)."""
    k1, k2, k3, k4 = extra
    t2 = jnp.sum(uu * uu)
    return uu * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def _simple_radial_fisheye(extra, uu):
    """theta_d = theta (1 + k theta^2)."""
    t2 = jnp.sum(uu * uu)
    return uu * (1 + extra[0] * t2)


def _radial_fisheye(extra, uu):
    """theta_d = theta (1 + k1 theta^2 + k2 theta^4)."""
    t2 = jnp.sum(uu * uu)
    return uu * (1 + extra[0] * t2 + extra[1] * t2 * t2)


def _thin_prism_fisheye(extra, uu):
    """Weng et al. 1992 on the fisheye plane: radial k1..k4 (theta^2..theta^8), decentering
    p1, p2 (OpenCV convention) and thin prism sx1, sy1 (times theta^2)."""
    k1, k2, p1, p2, k3, k4, sx1, sy1 = extra
    u, v = uu
    r2 = u * u + v * v
    radial = r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)))
    return jnp.stack([u + u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u * u) + sx1 * r2,
                      v + v * radial + 2 * p2 * u * v + p1 * (r2 + 2 * v * v) + sy1 * r2])


def _rad_tan_thin_prism(extra, uu):
    """Project Aria "Fisheye624": radial k0..k5 (theta^2..theta^12) first, then on the radially
    distorted point (x, y), r^2 = x^2 + y^2: x += 2 p1 x y + p0 (r^2 + 2 x^2) + s0 r^2 + s1 r^4,
    y += 2 p0 x y + p1 (r^2 + 2 y^2) + s2 r^2 + s3 r^4. (p0 plays OpenCV's p2, p1 OpenCV's p1.)"""
    k = extra[:6]
    p0, p1, s0, s1, s2, s3 = extra[6:]
    t2 = jnp.sum(uu * uu)
    radial = 1.0
    power = 1.0
    for i in range(6):
        power = power * t2
        radial = radial + k[i] * power
    x, y = uu * radial
    r2 = x * x + y * y
    r4 = r2 * r2
    return jnp.stack([x + 2 * p1 * x * y + p0 * (r2 + 2 * x * x) + s0 * r2 + s1 * r4,
                      y + 2 * p0 * x * y + p1 * (r2 + 2 * y * y) + s2 * r2 + s3 * r4])


OPENCV_FISHEYE = register_model(
    fisheye_model("OPENCV_FISHEYE", ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"), _kb,
                  doc="Kannala-Brandt fisheye, as cv2.fisheye.projectPoints and COLMAP "
                      "OPENCV_FISHEYE: " + (_kb.__doc__ or ""))
)
SIMPLE_RADIAL_FISHEYE = register_model(
    fisheye_model("SIMPLE_RADIAL_FISHEYE", ("f", "cx", "cy", "k"), _simple_radial_fisheye,
                  focal_names=("f",))
)
RADIAL_FISHEYE = register_model(
    fisheye_model("RADIAL_FISHEYE", ("f", "cx", "cy", "k1", "k2"), _radial_fisheye,
                  focal_names=("f",))
)
THIN_PRISM_FISHEYE = register_model(
    fisheye_model(
        "THIN_PRISM_FISHEYE",
        ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "sx1", "sy1"),
        _thin_prism_fisheye,
    )
)
RAD_TAN_THIN_PRISM_FISHEYE = register_model(
    fisheye_model(
        "RAD_TAN_THIN_PRISM_FISHEYE",
        ("fx", "fy", "cx", "cy", "k0", "k1", "k2", "k3", "k4", "k5", "p0", "p1",
         "s0", "s1", "s2", "s3"),
        _rad_tan_thin_prism,
    )
)
SIMPLE_FISHEYE = register_model(
    fisheye_model("SIMPLE_FISHEYE", ("f", "cx", "cy"), None, focal_names=("f",),
                  doc="Equidistant fisheye without distortion: r_px = f theta.")
)
FISHEYE = register_model(
    fisheye_model("FISHEYE", ("fx", "fy", "cx", "cy"), None,
                  doc="Equidistant fisheye without distortion: u = fx theta x/r + cx, likewise v.")
)
