"""Multi-view triangulation: linear ray intersection, then Gauss-Newton on reprojection error.

Observations are a struct of arrays (one row per image observation, `point_idx` says which
point); per-point sums use `segment_sum`, so any number of views per point works in one
vmapped pass. Poses are cam_from_world: p_cam = R X + t, centre C = -R^T t.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ..camera import get_model
from . import so3


def _segsum(x, idx, n):
    return jax.ops.segment_sum(x, idx, num_segments=n)


def _solve3(A, b, eps):
    """Batched 3x3 solve with a relative ridge so a degenerate (single-ray) point stays finite."""
    tr = jnp.trace(A, axis1=-2, axis2=-1)[..., None, None]
    A = A + eps * (tr + 1.0) * jnp.eye(3, dtype=A.dtype)
    return jnp.linalg.solve(A, b[..., None])[..., 0]


def triangulate_rays(centers, directions, point_idx, num_points, weights=None):
    """Least-squares intersection of world rays: X = argmin sum_k w_k |(I - d_k d_k^T)(X - C_k)|^2.

    Args:
        centers: (n_obs, 3) ray origins (camera centres, world). directions: (n_obs, 3) world
            directions (any length, sign irrelevant). point_idx: (n_obs,) int. num_points: int.
        weights: (n_obs,) optional.
    Returns:
        (num_points, 3) points; points with fewer than two independent rays are regularised
        towards the origin by a tiny ridge (check `triangulation_angle` or counts before use).
    """
    d = directions / jnp.linalg.norm(directions, axis=-1, keepdims=True)
    P = jnp.eye(3, dtype=d.dtype) - d[:, :, None] * d[:, None, :]
    if weights is not None:
        P = P * weights[:, None, None]
    A = _segsum(P, point_idx, num_points)
    b = _segsum(jnp.einsum("nij,nj->ni", P, centers), point_idx, num_points)
    return _solve3(A, b, 1e3 * jnp.finfo(d.dtype).eps)


def camera_rays(model_name, params, pixels):
    """Camera-frame ray directions (n_obs, 3) of pixels for any registered model, pointing to
    where the model sees (z > 0 for the usual models, z < 0 for BAL)."""
    model = get_model(model_name)
    ray = jax.vmap(model.unproject)(params, pixels)
    if model.ray_kind == "unit" or ray.shape[-1] == 3:
        return ray
    one = jnp.ones(ray.shape[:-1] + (1,), ray.dtype)
    fwd = jnp.concatenate([ray, one], -1)
    bwd = jnp.concatenate([ray, -one], -1)
    ok = jax.vmap(lambda p, x: model.project(p, x)[1])(params, fwd)
    return jnp.where(ok[:, None], fwd, bwd)


@partial(jax.jit, static_argnames=("model_name", "num_points"))
def triangulate(model_name, params, quat_wxyz, translation, pixels, point_idx, num_points,
                sigma_px=None, iterations: int = 10, points0=None):
    """Linear + refined multi-view triangulation (jit-compiled; batches under vmap).

    Args:
        model_name: registered camera model. params: (n_obs, num_params) intrinsics of each
            observation's camera. quat_wxyz (n_obs, 4), translation (n_obs, 3): cam_from_world
            of each observation's image. pixels: (n_obs, 2). point_idx: (n_obs,) in
            [0, num_points). sigma_px: optional (n_obs,) pixel standard deviations.
        iterations: Gauss-Newton iterations on the reprojection error after the linear start.
        points0: optional (num_points, 3) start for Gauss-Newton instead of the linear ray
            intersection (e.g. the previous estimate of points that moved little).
    Returns:
        dict(points (num_points, 3), num_views (num_points,), rms_px (num_points,) final RMS
        reprojection error per point (2D norm), valid (num_points,) >= 2 views and finite).
    """
    model = get_model(model_name)
    dtype = translation.dtype
    R = so3.matrix_from_quat(quat_wxyz)
    if points0 is None:
        centers = -jnp.einsum("nji,nj->ni", R, translation)
        rays_cam = camera_rays(model_name, params, pixels)
        dirs = jnp.einsum("nji,nj->ni", R, rays_cam)
        X = triangulate_rays(centers, dirs, point_idx, num_points)
    else:
        X = jnp.asarray(points0, dtype)
    w = jnp.ones(pixels.shape[0], dtype) if sigma_px is None else 1.0 / sigma_px

    def res(x, p, r, t, uv, wk):
        return (model.project(p, r @ x + t)[0] - uv) * wk

    def gn(_, X):
        Xo = X[point_idx]
        e = jax.vmap(res)(Xo, params, R, translation, pixels, w)
        J = jax.vmap(jax.jacfwd(res))(Xo, params, R, translation, pixels, w)
        A = _segsum(jnp.einsum("nri,nrj->nij", J, J), point_idx, num_points)
        b = _segsum(jnp.einsum("nri,nr->ni", J, e), point_idx, num_points)
        dx = _solve3(A, b, 1e3 * jnp.finfo(dtype).eps)
        Xn = X - dx
        # keep the step only where it lowers the cost (guards against bad linear starts)
        en = jax.vmap(res)(Xn[point_idx], params, R, translation, pixels, w)
        c0 = _segsum(jnp.sum(e * e, -1), point_idx, num_points)
        c1 = _segsum(jnp.sum(en * en, -1), point_idx, num_points)
        good = jnp.isfinite(c1) & (c1 <= c0)
        return jnp.where(good[:, None], Xn, X)

    X = jax.lax.fori_loop(0, iterations, gn, X)
    e = jax.vmap(res)(X[point_idx], params, R, translation, pixels, jnp.ones_like(w))
    n = _segsum(jnp.ones_like(w), point_idx, num_points)
    rms = jnp.sqrt(_segsum(jnp.sum(e * e, -1), point_idx, num_points) / jnp.maximum(n, 1))
    valid = (n >= 2) & jnp.all(jnp.isfinite(X), -1)
    return dict(points=X, num_views=n.astype(jnp.int32), rms_px=rms, valid=valid)
