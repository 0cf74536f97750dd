"""Fitzgibbon's one-parameter division model (COLMAP SIMPLE_DIVISION: f, cx, cy, k; DIVISION:
fx, fy, cx, cy, k).

The image point m (normalized, m = (u - cx) / fx, ...) and the ray are related by
(m, 1 + k |m|^2) ~ P. Projection solves the quadratic: rho = |P_xy|,
m = 2 P_xy / (P_z + sqrt(P_z^2 - 4 k rho^2)); valid where the root is real and the denominator
positive (with k < 0 that includes rays beyond 90 degrees: the model reaches past 180 degrees).
Unprojection is closed form: cam_from_img returns m / (1 + k |m|^2) (x/z, y/z, as pycolmap's
cam_from_img; finite placeholder where the ray points backwards), cam_ray_from_img the unit ray
along (m, 1 + k |m|^2), valid in both hemispheres.
"""

import jax.numpy as jnp

from ._project import safe_sqrt, _focal_pair
from ._registry import CameraModel, register_model


def _make(name, param_names, n_f):
    n_fc = n_f + 2

    def project(params, p):
        k = params[n_fc]
        rho2 = p[0] * p[0] + p[1] * p[1]
        disc2 = p[2] * p[2] - 4 * rho2 * k
        disc = safe_sqrt(disc2)
        den = p[2] + disc
        scale = jnp.maximum(jnp.sqrt(rho2 + p[2] * p[2]), jnp.finfo(p.dtype).tiny)
        valid = (disc2 >= 0) & (den > jnp.finfo(p.dtype).eps * scale)
        den_safe = jnp.where(valid, den, 1.0)  # safe where: untaken branch stays finite
        m = 2 * p[:2] / den_safe
        return _focal_pair(params, n_f) * m + params[n_f:n_fc], valid

    def cam_ray(params, uv):
        k = params[n_fc]
        m = (uv - params[n_f:n_fc]) / _focal_pair(params, n_f)
        v = jnp.concatenate([m, (1 + k * jnp.sum(m * m))[None]])
        return v / jnp.sqrt(jnp.sum(v * v))

    def unproject(params, uv):
        ray = cam_ray(params, uv)
        front = ray[2] > jnp.finfo(ray.dtype).eps
        return ray[:2] / jnp.where(front, ray[2], 1.0)  # safe where

    return CameraModel(
        name=name, param_names=param_names, project=project, unproject=unproject,
        cam_ray=cam_ray, beyond_hemisphere=True, focal_names=param_names[:n_f],
        principal_point_names=("cx", "cy"), doc=__doc__,
    )


SIMPLE_DIVISION = register_model(_make("SIMPLE_DIVISION", ("f", "cx", "cy", "k"), 1))
DIVISION = register_model(_make("DIVISION", ("fx", "fy", "cx", "cy", "k"), 2))
