"""Enhanced Unified Camera Model (Khomutenko, Garcia, Martinet 2016), COLMAP EUCM:
fx, fy, cx, cy, alpha, beta.

d = sqrt(beta (x^2 + y^2) + z^2), m = P_xy / (alpha d + (1 - alpha) z), u = fx m_x + cx.
Valid (Usenko et al. 2018) where z > -w d, w = (1 - alpha) / alpha if alpha > 0.5 else
alpha / (1 - alpha): for alpha > 0.5 the model covers more than 180 degrees. COLMAP stops at
z > 0 and agrees where both are defined. Unprojection in closed form: cam_ray_from_img gives the
unit ray along (m_x, m_y, (1 - beta alpha^2 r^2) / (alpha sqrt(1 - (2 alpha - 1) beta r^2) +
1 - alpha)), both hemispheres; cam_from_img its x/z, y/z, as pycolmap's cam_from_img (finite
placeholder where the ray points backwards).
"""

import jax.numpy as jnp

from ._project import safe_sqrt
from ._registry import CameraModel, register_model


def _project(params, p):
    f, c, alpha, beta = params[:2], params[2:4], params[4], params[5]
    x, y, z = p
    d = safe_sqrt(beta * (x * x + y * y) + z * z)
    den = alpha * d + (1 - alpha) * z
    w = jnp.where(alpha > 0.5, (1 - alpha) / jnp.where(alpha > 0.5, alpha, 1.0),
                  alpha / jnp.where(alpha < 1, 1 - alpha, 1.0))
    scale = jnp.sqrt(x * x + y * y + z * z)
    eps = jnp.finfo(p.dtype).eps
    valid = (den > eps * scale) & (z > -w * d) & (scale > jnp.finfo(p.dtype).tiny)
    den_safe = jnp.where(valid, den, 1.0)  # safe where
    return f * p[:2] / den_safe + c, valid


def _cam_ray(params, uv):
    f, c, alpha, beta = params[:2], params[2:4], params[4], params[5]
    m = (uv - c) / f
    r2 = jnp.sum(m * m)
    rad = 1 - (2 * alpha - 1) * beta * r2
    mz = (1 - beta * alpha * alpha * r2) / (alpha * safe_sqrt(jnp.maximum(rad, 0.0)) + 1 - alpha)
    v = jnp.concatenate([m, mz[None]])
    return v / jnp.sqrt(jnp.sum(v * v))


def _unproject(params, uv):
    ray = _cam_ray(params, uv)
    front = ray[2] > jnp.finfo(ray.dtype).eps
    return ray[:2] / jnp.where(front, ray[2], 1.0)  # safe where


EUCM = register_model(
    CameraModel(
        name="EUCM", param_names=("fx", "fy", "cx", "cy", "alpha", "beta"), project=_project,
        unproject=_unproject, cam_ray=_cam_ray, beyond_hemisphere=True, focal_names=("fx", "fy"),
        principal_point_names=("cx", "cy"), doc=__doc__,
        initial=lambda w, h, f: [f, f, w / 2.0, h / 2.0, 0.0, 1.0],
    )
)
