"""COLMAP FOV model (Devernay & Faugeras 2001, used by Project Tango): params fx, fy, cx, cy, omega.

On the z = 1 plane, r_d = atan(2 r tan(omega / 2)) / omega, so xy_d = xy r_d / r; inverse in
closed form, r = tan(r_d omega) / (2 tan(omega / 2)) (defined for r_d omega < pi/2). Perspective
(valid where z > 0); cam_from_img returns (x/z, y/z) as pycolmap does.

COLMAP evaluates truncated Taylor series where omega^2 < 1e-4 or r^2 < 1e-4; this module uses
the exact formula everywhere (series only where they are exact to float64), so near the axis or
for omega -> 0 the two differ by up to ~1e-8 relative (COLMAP's truncation error).
"""

import jax.numpy as jnp

from ._project import atan_over_sq, perspective_model, tan_over_sq
from ._registry import register_model


def _fov_distort(extra, xy):
    """xy_d = xy atan(2 r tan(omega/2)) / (r omega)."""
    omega = extra[0]
    r2 = jnp.sum(xy * xy)
    a_over_omega = tan_over_sq((omega / 2) ** 2)  # 2 tan(omega/2) / omega, -> 1 as omega -> 0
    a = omega * a_over_omega
    return xy * atan_over_sq(r2 * a * a) * a_over_omega


def _fov_undistort(extra, xy_d):
    """xy = xy_d tan(r_d omega) / (2 r_d tan(omega/2))."""
    omega = extra[0]
    rd2 = jnp.sum(xy_d * xy_d)
    t2 = jnp.minimum(rd2 * omega * omega, (0.5 * jnp.pi) ** 2 * (1 - 1e-12))  # stay finite
    return xy_d * tan_over_sq(t2) / tan_over_sq((omega / 2) ** 2)


FOV = register_model(
    perspective_model(
        "FOV", ("fx", "fy", "cx", "cy", "omega"), _fov_distort, undistort=_fov_undistort,
        doc=__doc__,
        initial=lambda w, h, f: [f, f, w / 2.0, h / 2.0, 1e-2],  # COLMAP: omega must not be 0
    )
)
