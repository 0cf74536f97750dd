"""The posterior covariance of the camera-side unknowns at a solution (pure, jit-able).

Dense through the Schur complement: S = U - W V^-1 W^T at the solution, undamped, under the
covariance's gauge mask, inverted by its Cholesky factor. sigma0 comes from the redundancy
(conditions minus free unknowns)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from . import _kernels as K
from .data import ProblemData
from .linear import ReducedCameraSystem
from .normal import normal_blocks
from .plan import Structure

COV_DENSE_MAX = 6000  # camera-side unknowns up to which the posterior covariance is dense


def posterior_covariance(st: Structure, y, data: ProblemData, cost) -> dict:
    """Posterior covariance sigma0^2 S^-1 of the camera-side unknowns (see module docstring).
    Rotations are re-based at the solution first (R0 = R, omega = 0), so a pose's omega is
    the left perturbation of its adjusted rotation, R = exp(omega) R_hat (the tangent Ceres
    and COLMAP report), not the increment from the start (they differ by J_l(omega)).

    Returns camera_cov_unscaled (n_c, n_c) S^-1 (zero on held columns), W, Vinv, active,
    cmask, pd (the factor is finite), redundancy, sigma0 (unitless) and intrinsics_cov
    (sigma0^2 S^-1 over the intrinsic columns, in the intrinsics' units squared)."""
    from ..geometry import so3

    if y.rot is not None and st.n_img:
        qn = so3.quat_multiply(so3.quat_from_axis_angle(y.rot), data.quat_wxyz)
        data = eqx.tree_at(lambda d: d.quat_wxyz, data,
                           qn / jnp.linalg.norm(qn, axis=-1, keepdims=True))
        y = eqx.tree_at(lambda u: u.rot, y, jnp.zeros_like(y.rot))
    b = normal_blocks(st, y, data, data.cov_pose_mask)
    Vinv = K.inv3(b.V)
    S = ReducedCameraSystem(blocks=b, Vinv=Vinv, lam=jnp.zeros((), cost.dtype), data=data,
                            st=st).as_matrix()
    L = jnp.linalg.cholesky(S)
    Sinv = jax.scipy.linalg.cho_solve((L, True), jnp.eye(st.n_c, dtype=cost.dtype))
    Sinv = Sinv * b.cmask[:, None] * b.cmask[None, :]
    n_res = data.reprojection.num_conditions() + sum(t.num_conditions() for t in data.priors)
    red = n_res - (jnp.sum(b.cmask) + 3.0 * jnp.sum(b.active))
    sigma0_sq = 2.0 * cost / jnp.maximum(red, 1.0)
    ni = 6 * st.n_img
    return dict(camera_cov_unscaled=Sinv, W=b.W, Vinv=Vinv, active=b.active, cmask=b.cmask,
                pd=jnp.all(jnp.isfinite(L)), redundancy=red, sigma0=jnp.sqrt(sigma0_sq),
                intrinsics_cov=sigma0_sq * Sinv[ni:, ni:])
