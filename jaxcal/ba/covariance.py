"""The posterior covariance of the camera-side unknowns at a solution.

Through the Schur complement: S = U - W V^-1 W^T at the solution, undamped, under the
covariance's gauge mask. Up to COV_DENSE_MAX camera-side unknowns S is inverted whole by its
dense Cholesky factor (pure, jit-able); beyond, the compiled part returns S as COO triplets
and the host takes its selected inverse (`selected_inverse`: S^-1 on the sparse factor's
pattern, which holds every pose's block, the intrinsics and every camera pair a point's
covariance reads), so a large block gets per-image and per-point sigmas without the
n_c x n_c inverse. sigma0 comes from the redundancy (conditions minus free unknowns)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _kernels as K
from .data import ProblemData
from .linear import ReducedCameraSystem
from .normal import normal_blocks
from .plan import Structure
from .solve_output import CovarianceOutput

COV_DENSE_MAX = 6000  # camera-side unknowns up to which the posterior covariance is dense


def covariance_inverse(st: Structure, options) -> str:
    """"dense" or "selected": how `options`' posterior covariance inverts S (module
    docstring; `SolveOptions.covariance_inverse`, "auto" by COV_DENSE_MAX)."""
    how = options.covariance_inverse
    if how == "auto":
        how = "selected" if st.n_c > COV_DENSE_MAX else "dense"
    return how


def _reduced_system(st: Structure, y, data: ProblemData):
    """(the undamped ReducedCameraSystem, its normal blocks, V^-1) under the covariance's
    mask, with the rotations re-based at y (see `posterior_covariance`)."""
    from ..geometry import so3

    if y.rot is not None and st.n_img:
        qn = so3.quat_multiply(so3.quat_from_axis_angle(y.rot), data.quat_wxyz)
        data = eqx.tree_at(lambda d: d.quat_wxyz, data,
                           qn / jnp.linalg.norm(qn, axis=-1, keepdims=True))
        y = eqx.tree_at(lambda u: u.rot, y, jnp.zeros_like(y.rot))
    b = normal_blocks(st, y, data, data.cov_pose_mask)
    Vinv = K.inv3(b.V)
    op = ReducedCameraSystem(blocks=b, Vinv=Vinv, lam=jnp.zeros((), b.gc.dtype), data=data,
                             st=st)
    return op, b, Vinv


def _reduced_at_solution(st: Structure, y, data: ProblemData):
    """(S (n_c, n_c), the normal blocks, V^-1): `_reduced_system` as a dense matrix."""
    op, b, Vinv = _reduced_system(st, y, data)
    return op.as_matrix(), b, Vinv


@eqx.filter_jit
def null_direction(st: Structure, y, data: ProblemData):
    """(unit vector (n_c,), eigenvalue): the direction of least curvature of S at y, on the
    free columns (the covariance's mask), for naming what a singular system leaves
    undetermined. Compiled only when a covariance's factorisation failed."""
    S, b, _ = _reduced_at_solution(st, y, data)
    w, v = jnp.linalg.eigh(S)
    return v[:, 0] * b.cmask, w[0]


def describe_null(layout, vec, top: int = 4) -> str:
    """"image3.tx (0.71), image3.ty (0.70)": the unknowns that carry most of a null
    direction `vec` (n_c,), by the plan's parameter-block names."""
    vec = np.asarray(vec, float)
    order = np.argsort(-np.abs(vec))[:top]
    keep = [int(c) for c in order if abs(vec[c]) >= 0.1]
    return ", ".join(f"{layout.label(c)} ({abs(vec[c]):.2f})" for c in keep or order[:1])


def posterior_covariance(st: Structure, y, data: ProblemData, cost) -> CovarianceOutput:
    """Posterior covariance sigma0^2 S^-1 of the camera-side unknowns (see module docstring).
    Rotations are re-based at the solution first (R0 = R, omega = 0), so a pose's omega is
    the left perturbation of its adjusted rotation, R = exp(omega) R_hat (the tangent Ceres
    and COLMAP report), not the increment from the start (they differ by J_l(omega)).

    Returns the `CovarianceOutput` (its docstring: fields and units)."""
    S, b, Vinv = _reduced_at_solution(st, y, data)
    L = jnp.linalg.cholesky(S)
    Sinv = jax.scipy.linalg.cho_solve((L, True), jnp.eye(st.n_c, dtype=cost.dtype))
    Sinv = Sinv * b.cmask[:, None] * b.cmask[None, :]
    red, sigma0_sq = _redundancy(st, data, b, cost)
    ni = 6 * st.n_img
    return CovarianceOutput(camera_cov_unscaled=Sinv, W=b.W, Vinv=Vinv, active=b.active,
                            cmask=b.cmask, pd=jnp.all(jnp.isfinite(L)), redundancy=red,
                            sigma0=jnp.sqrt(sigma0_sq),
                            intrinsics_cov=sigma0_sq * Sinv[ni:st.kept_col0, ni:st.kept_col0])


def _redundancy(st: Structure, data: ProblemData, b, cost):
    """(redundancy: conditions minus free unknowns, sigma0^2 = 2 cost / redundancy)."""
    n_res = data.reprojection.num_conditions() + sum(t.num_conditions() for t in data.priors)
    red = n_res - (jnp.sum(b.cmask) + 3.0 * jnp.sum(b.active))
    return red, 2.0 * cost / jnp.maximum(red, 1.0)


def posterior_covariance_parts(st: Structure, y, data: ProblemData, cost) -> CovarianceOutput:
    """The selected-inverse path's compiled part: `posterior_covariance`'s output with S as
    COO triplets (`reduced_coo`, `ReducedCameraSystem.coo()`: identity on the held columns)
    in place of S^-1; `finish_selected` inverts it on the host."""
    op, b, Vinv = _reduced_system(st, y, data)
    red, sigma0_sq = _redundancy(st, data, b, cost)
    return CovarianceOutput(W=b.W, Vinv=Vinv, active=b.active, cmask=b.cmask,
                            pd=jnp.ones((), bool), redundancy=red, sigma0=jnp.sqrt(sigma0_sq),
                            reduced_coo=op.coo())


def finish_selected(st: Structure, cov: CovarianceOutput) -> CovarianceOutput:
    """`posterior_covariance_parts`' output (on the host) with S^-1 as a
    `SelectedCovariance`; pd False (and no inverse) where S is not positive definite.
    intrinsics_cov stays None: the block between intrinsic groups that share no point lies
    outside the factor's pattern (one solve per column), and the report reads each group's
    own block from camera_cov_unscaled."""
    import dataclasses

    from .selected_inverse import selected_covariance

    rows, cols, vals = (np.asarray(a) for a in cov.reduced_coo)
    cmask = np.asarray(cov.cmask, np.float64)
    C = selected_covariance(st.n_c, rows, cols, vals, cmask)
    if C is None:
        return dataclasses.replace(cov, pd=np.zeros((), bool), reduced_coo=None)
    return dataclasses.replace(cov, camera_cov_unscaled=C, reduced_coo=None,
                               pd=np.ones((), bool))
