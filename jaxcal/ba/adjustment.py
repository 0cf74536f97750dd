"""`solve`: the self-calibrating bundle adjustment, and `make_core`: its pure, jit- and
vmap-able core for Monte Carlo.

Problem -> `plan.analyze` (host, once) -> `problem_data` (dynamic arrays) -> the compiled
core -> `result.build_result`. The core is the Levenberg-Marquardt solve of `lm`: on one
device host-stepped (`stepped.run_stepped`, an executable per phase of a step, for the
compiler's peak memory), sharded over several and in `Core` the one-executable optimistix loop
(`lm.run_solve`); then the posterior covariance.
Cost (Ceres convention): 0.5 * sum rho(|r_k / sigma_k|^2) over reprojection residuals (px)
plus 0.5 * |prior residual|^2 for every prior term (GCPs, camera positions, intrinsics).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._blas import blas_threads
from .._x64 import require_x64
from . import _kernels as K
from .config import Gauge, Refine, SolveOptions
from .data import PlanIndex, ProblemData, solution
from .executables import compiled, executables
from .linear import ReducedCameraSystem
from .lm import Termination, run_solve
from .normal import normal_blocks
from .plan import Plan, Structure, analyze
from ..model.problem import BundleProblem
from .result import BundleResult, SolveError, Summary, build_result
from .stepped import run_stepped
from .terms import (CameraPositionPrior, IntrinsicPrior, PointPrior, ReprojectionTerm,
                    RigCameraPositionPrior, RigViewReprojection)

COV_DENSE_MAX = 6000  # camera-side unknowns up to which the posterior covariance is dense

__all__ = ["solve", "make_core", "Core", "BundleResult", "Summary", "SolveError",
           "problem_data", "Termination"]


# -------------------------------------------------------------------------------- data


def _intrinsic_prior(plan: Plan, problem: BundleProblem) -> IntrinsicPrior:
    """The prior's square-root information on each group's free solve columns. A parameter
    whose prior variance is inf has no prior (zero information), so a problem may carry the
    term with no information at all: the same compiled solve as a problem with a prior."""
    st = plan.structure
    cols = np.asarray(st.intr_cols)
    mean = np.asarray(problem.intrinsic_prior_mean, np.float64)[:, cols]
    cov = np.asarray(problem.intrinsic_prior_cov, np.float64)
    L = np.zeros((st.n_cam, st.k, st.k))
    for g in range(st.n_cam):
        free = np.flatnonzero(plan.intr_mask[g] > 0)
        free = free[np.isfinite(np.diag(cov[g])[cols[free]])]
        if not free.size:
            continue
        c = cov[g][np.ix_(cols[free], cols[free])]
        try:
            Lf = np.linalg.cholesky(np.linalg.inv(c)).T  # Lf^T Lf = information
        except np.linalg.LinAlgError:
            Lf = None
        if Lf is None or not np.all(np.isfinite(Lf)):
            raise ValueError(f"BundleProblem.intrinsic_prior_cov[{g}] restricted to the free "
                             f"parameters {cols[free].tolist()} with finite variance is not "
                             "positive definite.")
        L[g][np.ix_(free, free)] = Lf
    mean = np.where(np.isfinite(mean), mean, 0.0)
    return IntrinsicPrior(mean=jnp.asarray(mean), sqrt_info=jnp.asarray(L))


def problem_data(plan: Plan, problem: BundleProblem, obs_inlier=None,
                 terms: tuple = ()) -> ProblemData:
    """The dynamic inputs of the compiled core for `problem` under `plan` (obs_inlier:
    optional (n_obs,) bool; excluded observations get weight 0; terms: further
    `terms.AbstractTerm`s appended to the problem's own prior terms)."""
    # jax.device_put, not jnp.asarray: on the CPU it aliases the (aligned) numpy buffer
    # instead of copying it, and the plan keeps its index arrays anyway (1000-image UAV grid:
    # ~190 MB of index and observation arrays no longer held twice during the solve)
    f = lambda a: jax.device_put(np.asarray(a, dtype=np.float64))  # noqa: E731
    q, t = np.asarray(problem.quat_wxyz, np.float64), problem.translation
    if problem.rig is not None:  # the pose blocks: sensors, then frames (ba.rig_layout)
        q, t = problem.rig.block_poses()
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    n_obs = problem.num_observations
    sigma = (np.asarray(problem.obs_sigma_px, np.float64) if problem.obs_sigma_px is not None
             else np.ones(n_obs))
    w = 1.0 / sigma
    if obs_inlier is not None:
        w = np.where(obs_inlier, w, 0.0)
    index = PlanIndex(**{k: jax.device_put(a) for k, a in plan.index.items()})
    opts = plan.options
    robust = (None if problem.obs_robust is None or opts.loss == "trivial"
              else f(np.asarray(problem.obs_robust, bool)))
    obs = dict(pixels=f(problem.obs_pixels), weight=f(w), obs_img=index.obs_img,
               obs_pt=index.obs_pt, obs_grp=index.obs_grp, obs_cols=index.obs_cols,
               robust=robust, loss=opts.loss, loss_scale=float(opts.loss_scale_px))
    if problem.rig is not None:
        vb = problem.rig.view_blocks().astype(np.int32)  # (frame block, sensor block)
        rep = RigViewReprojection(**obs, view_frame=jnp.asarray(vb[:, 0]),
                                  view_sensor=jnp.asarray(vb[:, 1]))
    else:
        rep = ReprojectionTerm(**obs)
    priors = []
    if "gcp" in plan.terms:
        gs = np.asarray(problem.gcp_sigma, np.float64)
        wg = np.where(np.isfinite(gs) & (gs > 0), 1.0 / np.where(gs > 0, gs, 1.0), 0.0)
        priors.append(PointPrior(point_idx=jnp.asarray(np.asarray(problem.gcp_point, np.int32)),
                                 xyz=f(problem.gcp_xyz), weight=f(wg)))
    if "position" in plan.terms:
        ps = np.asarray(problem.position_prior_sigma, np.float64)
        ok = np.all(np.isfinite(ps) & (ps > 0), axis=1, keepdims=True)
        pos = dict(xyz=f(np.nan_to_num(np.asarray(problem.position_prior_xyz, np.float64))),
                   weight=f(np.where(ok, 1.0 / np.where(ok, ps, 1.0), 0.0)))
        if problem.rig is not None:
            priors.append(RigCameraPositionPrior(**pos, view_frame=rep.view_frame,
                                                 view_sensor=rep.view_sensor))
        else:
            priors.append(CameraPositionPrior(**pos))
    if "intrinsic" in plan.terms:
        priors.append(_intrinsic_prior(plan, problem))
    return ProblemData(intrinsics=f(problem.intrinsics), quat_wxyz=jnp.asarray(q),
                       translation=f(t), points=f(problem.points),
                       pose_mask=f(plan.pose_mask), cov_pose_mask=f(plan.cov_pose_mask),
                       intr_mask=f(plan.intr_mask), point_mask=f(plan.point_mask),
                       reprojection=rep, priors=tuple(priors) + _check_terms(terms),
                       index=index)


def _check_terms(terms) -> tuple:
    from .terms import AbstractTerm

    terms = tuple(terms)
    for i, t in enumerate(terms):
        if not isinstance(t, AbstractTerm):
            raise TypeError(f"solve(terms=...)[{i}] must be a jaxcal.ba.terms.AbstractTerm, got "
                            f"{type(t).__name__}.")
    return terms


# ---------------------------------------------------------------------- compiled functions


def _covariance(st: Structure, y, data: ProblemData, cost):
    """Posterior covariance sigma0^2 S^-1 of the camera-side unknowns (undamped, through the
    Schur complement) under the covariance's gauge mask; sigma0 from the redundancy.
    Rotations are re-based at the solution first (R0 = R, omega = 0), so a pose's omega is
    the left perturbation of its adjusted rotation, R = exp(omega) R_hat (the tangent Ceres
    and COLMAP report), not the increment from the start (they differ by J_l(omega))."""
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


def _solve_fn(st: Structure, options: SolveOptions, data: ProblemData):
    out = run_solve(st, options, data)
    out.update(solution(st, out["y"], data))
    return out


def _covariance_fn(st: Structure, options: SolveOptions, y, data: ProblemData, cost):
    return _covariance(st, y, data, cost)


def _core_fn(st: Structure, options: SolveOptions, data: ProblemData):
    out = _solve_fn(st, options, data)
    if options.covariance and st.n_c:
        out.update(_covariance(st, out["y"], data, out["final_cost"]))
    return out


_jitted_core = jax.jit(_core_fn, static_argnums=(0, 1))
_JITTED = {"solve": jax.jit(_solve_fn, static_argnums=(0, 1)),
           "covariance": jax.jit(_covariance_fn, static_argnums=(0, 1))}


def _run_compiled(what: str, st: Structure, options: SolveOptions, *args):
    """Run the solve or the covariance, compiling once per (structure, options, input
    shapes); returns (out, compile_s, run_s). The solve on one device is host-stepped
    (ba.stepped: a few small executables instead of one, for the compiler's peak memory);
    sharded over several it is the one-executable loop (its phases would hand sharded state
    from executable to executable)."""
    if what == "solve" and options.devices == 1:
        return run_stepped(st, options, *args)
    exe, compile_s = compiled(what, _JITTED[what], st, options, *args)
    t0 = time.perf_counter()
    with blas_threads(1):  # OpenBLAS's spinning workers would take a core from XLA (jaxcal._blas)
        out = jax.block_until_ready(exe(*args))
    return out, compile_s, time.perf_counter() - t0


def num_compiled() -> int:
    """How many solvers `solve` has compiled in this process (one per problem structure and
    SolveOptions; every fix pattern of a structure shares it)."""
    return len(executables("stepped")) + len(executables("solve"))


def _core_options(options: SolveOptions) -> SolveOptions:
    """The options that shape the compiled core (outlier rejection runs on the host)."""
    return dataclasses.replace(options, outlier_sigma=0.0, outlier_rounds=0)


# ---------------------------------------------------------------------------------- core


class Core:
    """Pure solve core for a fixed problem structure: `core(data) -> dict` (jit/vmap-able).

    `data = core.values(problem)` is a `ProblemData` pytree; `core.batch(problems)` stacks
    the leaves that differ between problems and returns (data, in_axes) for
    `jax.vmap(core, in_axes=(in_axes,))`. The output holds intrinsics, quat_wxyz,
    translation, points, initial_cost, final_cost, num_steps, num_accepted, termination (a
    `Termination` code), successful / max_steps_reached / nonfinite flags, and with
    covariance on: intrinsics_cov ((n_cam k) x (n_cam k) over the solve columns, sigma0^2
    included, zero on held columns), sigma0, redundancy.
    """

    def __init__(self, plan: Plan, terms: tuple = ()):
        self.plan = plan
        self.terms = tuple(terms)
        self.structure = plan.structure
        self.options = _core_options(plan.options)

    def values(self, problem: BundleProblem) -> ProblemData:
        return problem_data(self.plan, problem, terms=self.terms)

    def batch(self, problems) -> tuple[ProblemData, ProblemData]:
        datas = [self.values(p) for p in problems]
        leaves0, treedef = jax.tree_util.tree_flatten(datas[0])
        all_leaves = [jax.tree_util.tree_leaves(d) for d in datas]
        out, axes = [], []
        for j, a in enumerate(leaves0):
            vary = any(not np.array_equal(np.asarray(a), np.asarray(lv[j])) for lv in all_leaves[1:])
            out.append(jnp.stack([lv[j] for lv in all_leaves]) if vary else a)
            axes.append(0 if vary else None)
        return (jax.tree_util.tree_unflatten(treedef, out),
                jax.tree_util.tree_unflatten(treedef, axes))

    def __call__(self, data: ProblemData) -> dict:
        return _jitted_core(self.structure, self.options, data)


def _require_gauge(gauge, where):
    if gauge is None:
        raise ValueError(f"{where}(gauge=...) is required: state the datum (Gauge.controlled(), "
                         "Gauge.first_pose_and_scale(), Gauge.inner() or Gauge.free()).")


def make_core(problem: BundleProblem, refine: Refine = Refine(), gauge: Gauge | None = None,
              options: SolveOptions = SolveOptions(), terms: tuple = ()) -> Core:
    """Build the pure solve core for `problem`'s structure (see `Core`)."""
    require_x64()
    _require_gauge(gauge, "make_core")
    problem.validate()
    return Core(analyze(problem, refine, gauge, options, extra_terms=tuple(terms)), terms)


def solve(problem: BundleProblem, refine: Refine = Refine(), gauge: Gauge | None = None,
          options: SolveOptions = SolveOptions(), throw: bool = True,
          terms: tuple = ()) -> BundleResult:
    """Self-calibrating bundle adjustment.

    Args:
        problem: the data and initial values (see BundleProblem).
        refine: which parameters are free; fixed ones come back bitwise unchanged. Free/fixed
            is data: every fix pattern of one problem structure shares one compiled solver.
        gauge: the datum (required): Gauge.controlled() (GCPs / position priors / fixed
            points or images), Gauge.first_pose_and_scale(), Gauge.inner(), Gauge.free().
        options: method, loss, tolerances, linear solver, outlier rejection, covariance.
        throw: raise SolveError unless the termination is "converged".
        terms: further residual terms (`jaxcal.ba.terms.AbstractTerm`: a rig, hand-eye or
            distance constraint, ...) added to the cost beside the problem's own; the gauge
            analysis does not count them as datum.
    Returns:
        BundleResult (problem, summary, intrinsics_report, per_image, check_points, report()).
    Raises:
        ValueError: bad input or undefined datum. SolveError: failed solve with throw=True.
    """
    require_x64()
    _require_gauge(gauge, "solve")
    problem.validate()
    plan = analyze(problem, refine, gauge, options, extra_terms=tuple(terms))
    st = plan.structure
    core_opts = _core_options(options)
    if options.covariance and st.n_c > COV_DENSE_MAX:
        warnings.warn(f"covariance skipped: {st.n_c} camera-side unknowns exceed the dense "
                      f"limit {COV_DENSE_MAX}", RuntimeWarning, stacklevel=2)
        core_opts = dataclasses.replace(core_opts, covariance=False)
    inlier = np.ones(st.n_obs, bool)
    cur = problem
    compile_s = solve_s = cov_s = 0.0
    steps = accepted = 0
    initial_cost = None
    rounds = max(0, int(options.outlier_rounds)) if options.outlier_sigma > 0 else 0
    from .result import apply_solution, normalized_residuals, sigma0_plain, similarity_to_initial
    st_run = st
    for rnd in range(rounds + 1):
        data = problem_data(plan, cur, inlier, terms)
        if options.devices > 1:
            from .sharding import shard

            st_run, data = shard(st, data, options.devices)
        out, c_s, s_s = _run_compiled("solve", st_run, core_opts, data)
        compile_s += c_s
        solve_s += s_s
        if core_opts.covariance and st.n_c:  # (each round: its sigma0 sets the next threshold)
            cov, c_s, v_s = _run_compiled("covariance", st_run, core_opts, out["y"], data,
                                          out["final_cost"])
            compile_s += c_s
            cov_s += v_s
            out.update(cov)
        out = jax.tree_util.tree_map(np.asarray, out)
        steps += int(out["num_steps"]) - 1
        accepted += int(out["num_accepted"]) - 1
        if initial_cost is None:
            initial_cost = float(out["initial_cost"])
        cur = apply_solution(plan, cur, problem, out)
        if rnd == rounds:
            break
        sigma0 = float(out["sigma0"]) if "sigma0" in out else sigma0_plain(cur, inlier)
        nr = normalized_residuals(cur, problem)
        new_inlier = inlier & (np.max(np.abs(nr), axis=1) <= options.outlier_sigma * sigma0)
        if np.array_equal(new_inlier, inlier):
            break
        inlier = new_inlier
    if plan.gauge.similarity_to_initial:
        cur = similarity_to_initial(cur, problem)
    result = build_result(plan, problem, cur, out, inlier, initial_cost, steps, accepted,
                          compile_s, solve_s, cov_s)
    if throw and not result.summary.success:
        raise SolveError(f"bundle adjustment did not converge: {result.summary.brief()}")
    return result
