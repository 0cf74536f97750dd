"""`solve`: the self-calibrating bundle adjustment, and `make_core`: its pure, jit- and
vmap-able core for Monte Carlo.

Problem -> `plan.analyze` (host, once; `solve(plan=...)` reuses one) -> `problem_data`
(dynamic arrays) -> the compiled Levenberg-Marquardt solve of `lm`, run as
`SolveOptions.execution` says (`execution`: fused, host-stepped or sharded) -> the posterior
covariance (`covariance`) -> `result.build_result`.
Cost (Ceres convention): 0.5 * sum rho(|r_k / sigma_k|^2) over reprojection residuals (px)
plus 0.5 * |prior residual|^2 for every prior term (GCPs, camera positions, intrinsics).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from ..runtime.x64 import require_x64
from . import execution
from .config import Gauge, Refine, SolveOptions
from ..model.problem import BundleProblem
from .covariance import COV_DENSE_MAX, covariance_inverse, finish_selected
from .data import ProblemData
from .execution.fused import JITTED
from .lm import Termination
from .plan import Plan, analyze, check_plan
from .result import BundleResult, SolveError, Summary, build_result
from .terms import (CameraPositionPrior, IntrinsicPrior, PointPrior, ReprojectionTerm,
                    RigCameraPositionPrior, RigViewReprojection)

num_compiled = execution.num_compiled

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
    # instead of copying it, and the plan keeps its index arrays anyway, so the large index
    # and observation arrays are not held twice during the solve
    f = lambda a: jax.device_put(np.asarray(a, dtype=np.float64))  # noqa: E731
    q, t = np.asarray(problem.quat_wxyz, np.float64), problem.translation
    if problem.rig is not None:  # the pose blocks: sensors, then frames (model.rig_layout)
        q, t = problem.rig.block_poses()
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    n_obs = problem.num_observations
    sigma = (np.asarray(problem.obs_sigma_px, np.float64) if problem.obs_sigma_px is not None
             else np.ones(n_obs))
    w = 1.0 / sigma
    if obs_inlier is not None:
        w = np.where(obs_inlier, w, 0.0)
    index = jax.tree_util.tree_map(jax.device_put, plan.index)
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
        return JITTED["core"](self.structure, self.options, data)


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


def solve(problem: BundleProblem, *, plan: Plan | None = None, refine: Refine | None = None,
          gauge: Gauge | None = None, options: SolveOptions | None = None, throw: bool = True,
          terms: tuple = ()) -> BundleResult:
    """Self-calibrating bundle adjustment.

    Args:
        problem: the data and initial values (see BundleProblem).
        plan: a `Plan` from `analyze(problem, refine, gauge, options, extra_terms=terms)`,
            reused (the host analysis is skipped); it must have been built for a problem of
            this structure, and refine / gauge / options are then taken from it (passing
            different ones is an error).
        refine: which parameters are free (default `Refine()`); fixed ones come back bitwise
            unchanged. Free/fixed is data: every fix pattern of one problem structure shares
            one compiled solver.
        gauge: the datum (required without a plan): Gauge.controlled() (GCPs / position
            priors / fixed points or images), Gauge.first_pose_and_scale(), Gauge.inner(),
            Gauge.free().
        options: method, loss, tolerances, linear solver, execution, outlier rejection,
            covariance (default `SolveOptions()`).
        throw: raise SolveError unless the termination is "converged".
        terms: further residual terms (`jaxcal.ba.terms.AbstractTerm`: a rig, hand-eye or
            distance constraint, ...) added to the cost beside the problem's own; the gauge
            analysis does not count them as datum.
    Returns:
        BundleResult (problem, summary, intrinsics_report, per_image, check_points, report()).
    Raises:
        ValueError: bad input, undefined datum or a plan of another problem. SolveError: failed
        solve with throw=True.
    """
    require_x64()
    problem.validate()
    if plan is None:
        _require_gauge(gauge, "solve")
        refine = Refine() if refine is None else refine
        options = SolveOptions() if options is None else options
        plan = analyze(problem, refine, gauge, options, extra_terms=tuple(terms))
    else:
        check_plan(plan, problem, refine, gauge, options, tuple(terms))
        options = plan.options
    execution.resolve(options)
    st = plan.structure
    core_opts = _core_options(options)
    dense_cov = covariance_inverse(st, options) == "dense"
    if options.covariance and not dense_cov and options.devices > 1:
        warnings.warn(f"covariance skipped: {st.n_c} camera-side unknowns exceed the dense "
                      f"limit {COV_DENSE_MAX}, and the selected inverse runs on one device "
                      "(SolveOptions(devices=1))", RuntimeWarning, stacklevel=2)
        core_opts = dataclasses.replace(core_opts, covariance=False)
    inlier = np.ones(st.n_obs, bool)
    cur = problem
    compile_s = solve_s = cov_s = 0.0
    steps = accepted = 0
    initial_cost = None
    rounds = max(0, int(options.outlier_rounds)) if options.outlier_sigma > 0 else 0
    from .result import apply_solution, normalized_residuals, sigma0_plain, similarity_to_initial
    execution.check_memory(st, bool(core_opts.covariance) and dense_cov)
    st_run, null = st, None
    for rnd in range(rounds + 1):
        data = problem_data(plan, cur, inlier, terms)
        if execution.resolve(options) == "sharded":
            from .execution.sharded import shard

            st_run, data = shard(st, data, options.devices)
        # (how the covariance is inverted does not shape the solve: one executable for both)
        out, c_s, s_s = execution.run("solve", st_run, dataclasses.replace(
            core_opts, covariance_inverse="auto"), data)
        compile_s += c_s
        solve_s += s_s
        if core_opts.covariance and st.n_c:  # (each round: its sigma0 sets the next threshold)
            cov, c_s, v_s = execution.run("covariance", st_run, core_opts, out["y"], data,
                                          out["final_cost"])
            if cov.reduced_coo is not None:  # the selected inverse, on the host
                t_host = time.perf_counter()
                cov = finish_selected(st_run, jax.tree_util.tree_map(np.asarray, cov))
                v_s += time.perf_counter() - t_host
            compile_s += c_s
            cov_s += v_s
            out = out.with_covariance(cov)
            if not bool(cov.pd):  # name what the singular system leaves free (rare: compiled here)
                from .covariance import null_direction

                null = np.asarray(null_direction(st_run, out.y, data)[0])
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
                          compile_s, solve_s, cov_s, null)
    if throw and not result.summary.success:
        raise SolveError(f"bundle adjustment did not converge: {result.summary.brief()}")
    return result
