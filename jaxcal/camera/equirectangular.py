"""COLMAP EQUIRECTANGULAR (spherical panorama): params w, h (image width, height in px).

Not a perspective model: no focal length, principal point or distortion. Azimuth
theta = atan2(x, z) in (-pi, pi] (+x is +pi/2) spans the width, elevation
phi = atan2(-y, hypot(x, z)) in [-pi/2, pi/2] (up, -y, is +pi/2) spans the height:
u = (theta / 2 pi + 0.5) w, v = (0.5 - phi / pi) h, with COLMAP's pixel origin (top-left corner
at (0, 0)). Every non-zero direction projects (valid), the back hemisphere included; the seam
is at theta = pi. cam_from_img returns the unit ray (ray_kind "unit"); pycolmap's cam_from_img
is ray[:2] / ray[2] (front hemisphere only), its cam_ray_from_img the ray.
w and h are metadata: never refine them.
"""

import jax.numpy as jnp

from ._project import safe_sqrt
from ._registry import CameraModel, register_model


def _project(params, p):
    w, h = params[0], params[1]
    x, y, z = p
    horizontal = safe_sqrt(x * x + z * z)
    valid = (horizontal + jnp.abs(y)) > jnp.finfo(p.dtype).eps
    theta = jnp.arctan2(x, jnp.where(valid, z, 1.0))
    phi = jnp.arctan2(-y, jnp.where(valid, horizontal, 1.0))
    return jnp.stack([(theta / (2 * jnp.pi) + 0.5) * w, (0.5 - phi / jnp.pi) * h]), valid


def _unproject(params, uv):
    w, h = params[0], params[1]
    theta = 2 * jnp.pi * (uv[0] / w - 0.5)
    phi = jnp.pi * (0.5 - uv[1] / h)
    c = jnp.cos(phi)
    return jnp.stack([c * jnp.sin(theta), -jnp.sin(phi), c * jnp.cos(theta)])


EQUIRECTANGULAR = register_model(
    CameraModel(
        name="EQUIRECTANGULAR", param_names=("w", "h"), project=_project, unproject=_unproject,
        ray_kind="unit", beyond_hemisphere=True, focal_names=(), principal_point_names=(),
        metadata_names=("w", "h"),
        doc=__doc__, initial=lambda w, h, f: [float(w), float(h)],
    )
)
