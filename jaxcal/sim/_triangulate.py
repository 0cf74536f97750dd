"""Multi-view triangulation of check points with known cameras (jit- and vmap-able)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..camera import get_model
from ..geometry import so3


def triangulate_points(model, intrinsics, quat_wxyz, translation, obs_pixels, obs_image,
                       obs_point, points0, num_iters: int = 8):
    """Points minimising the pixel reprojection error, by Gauss-Newton from `points0`.

    intrinsics: (P,) one intrinsic group; quat_wxyz (n_img, 4), translation (n_img, 3)
    cam_from_world; obs_* the observations of the points (index into points0 (k, 3)).
    Returns (k, 3). Fixed iteration count, so it batches under vmap; from a start within
    metres of the answer it converges to machine precision in a few steps.
    """
    m = get_model(model)
    k = points0.shape[0]
    R = so3.matrix_from_quat(quat_wxyz)[obs_image]
    t = translation[obs_image]

    def proj(X, Ri, ti):
        return m.project(intrinsics, Ri @ X + ti)[0]

    jac = jax.vmap(jax.jacfwd(proj), in_axes=(0, 0, 0))
    proj_v = jax.vmap(proj)

    def body(_, X):
        Xo = X[obs_point]
        r = proj_v(Xo, R, t) - obs_pixels
        J = jac(Xo, R, t)  # (n, 2, 3)
        H = jax.ops.segment_sum(jnp.einsum("nai,naj->nij", J, J), obs_point, num_segments=k)
        g = jax.ops.segment_sum(jnp.einsum("nai,na->ni", J, r), obs_point, num_segments=k)
        H = H + jnp.eye(3, dtype=X.dtype) * (jnp.finfo(X.dtype).eps * 1e3)
        return X - jnp.linalg.solve(H, g[..., None])[..., 0]

    return jax.lax.fori_loop(0, num_iters, body, points0)
