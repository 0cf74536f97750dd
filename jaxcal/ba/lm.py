"""The structure-exploiting Levenberg-Marquardt solve on optimistix's public API.

`SchurLevenbergMarquardt` is an `optx.AbstractLeastSquaresSolver` composed as optimistix
composes its own: a descent (`SchurDescent`, an `optx.AbstractDescent`: the block normal
equations once per accepted step in `query`, the damped Schur step for every trial in `step`,
the reduced camera system solved by a `lineax` solver), a search (`CeresTrustRegion`, an
`optx.AbstractSearch` with Ceres's radius schedule, or `optx.LearningRate(1)` for
Gauss-Newton) and its own typed state. optimistix runs the loop (`optx.least_squares` in
`run_solve`: `Core`, vmap, sharded solves), max_steps, `throw` and RESULTS, or `ba.execution.stepped`
drives the same phases of `step` from the host; the solver adds Ceres's stopping rules
(relative cost decrease < ftol, gradient max-norm < gtol, minimum radius) and records why it
stopped as a `Termination` code.

The predicted reduction of the gain ratio comes from the descent's blocks
(`normal.damped_model_reduction` after an exact Cholesky solve, `normal.model_reduction`
after an inexact PCG one): optimistix's linearisation of the residuals is never formed.
"""

from __future__ import annotations

import enum
from collections.abc import Callable

import equinox as eqx
import jax
import numpy as np
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .data import ProblemData, Unknowns, initial_unknowns
from .linear import (BandedCholesky, SchurJacobiPCG, SchurReduction, eliminate_points,
                     reduced_system, solve_reduced)
from .normal import (NormalBlocks, cost_of, damped_model_reduction, model_reduction,
                     normal_blocks, normal_blocks_struct, residual_fn, split_step,
                     term_linearizations)
from .plan import Structure

MIN_RADIUS = 1e-32  # Ceres min_trust_region_radius: below it no decrease is possible


class Termination(enum.IntEnum):
    """Why a solve stopped (stored as an int32 in the solver state)."""

    RUNNING = 0
    FTOL = 1
    GTOL = 2
    XTOL = 3
    RADIUS = 4
    NONFINITE = 5

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Termination.RUNNING: "maximum number of steps reached",
    Termination.FTOL: "relative cost decrease below ftol",
    Termination.GTOL: "gradient max-norm below gtol",
    Termination.XTOL: "step and residual change below xtol (Cauchy test)",
    Termination.RADIUS: "trust region radius below 1e-32: no further decrease possible",
    Termination.NONFINITE: ("non-finite cost or step: the normal equations are singular or the "
                            "residuals overflow; check the datum (gauge) and weakly observed "
                            "parameters, or use method='lm'"),
}


class SchurDescentState(eqx.Module):
    """The block normal equations at the current point."""

    blocks: NormalBlocks


class SchurDescent(optx.AbstractDescent):
    """Damped Gauss-Newton step through the Schur complement: Marquardt diagonal damping
    lambda = 1 / (initial_radius * step_size), D = clip(diag(J^T J), 1e-6, 1e32);
    lambda = 0 for Gauss-Newton."""

    st: Structure = eqx.field(static=True)
    data: ProblemData
    linear_solver: lx.AbstractLinearSolver
    initial_radius: float = eqx.field(static=True)
    gauss_newton: bool = eqx.field(static=True)

    def init(self, y, f_info_struct):
        struct = normal_blocks_struct(self.st, y, self.data, self.data.pose_mask)
        zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), struct)
        return SchurDescentState(blocks=zeros)

    def linearize_terms(self, y):
        """The terms' rows linearised at y (`normal.term_linearizations`), for `query`."""
        return term_linearizations(self.st, y, self.data)

    def query(self, y, f_info, state, linearized=None):
        return SchurDescentState(blocks=normal_blocks(self.st, y, self.data, self.data.pose_mask,
                                                      previous=state.blocks,
                                                      linearized=linearized))

    def damping(self, step_size):
        if self.gauss_newton:
            return jnp.zeros((), jnp.result_type(step_size, float))
        return 1.0 / (self.initial_radius * step_size)

    # A step is three parts, which `ba.execution.stepped` runs as separate executables: eliminate the
    # points, factor the reduced camera system (dense Cholesky only: the other solvers'
    # states hold index arrays, Python sizes or the whole operator, so they factor in
    # `solve`), solve it and back-substitute.

    @property
    def factors_apart(self) -> bool:
        """Whether `factor` is a step of its own (its state: the dense Cholesky factor)."""
        return isinstance(self.linear_solver, lx.Cholesky)

    def eliminate(self, step_size, state) -> SchurReduction:
        return eliminate_points(self.st, state.blocks, self.data, self.damping(step_size))

    def factor(self, state, red: SchurReduction):
        """The linear solver's state (`lineax.AbstractLinearSolver.init`) for red's S."""
        return self.linear_solver.init(reduced_system(self.st, state.blocks, self.data, red), {})

    def solve(self, state, red: SchurReduction, factor=None):
        dc, dp = solve_reduced(self.st, state.blocks, self.data, red, self.linear_solver, factor)
        return split_step(self.st, dc, dp), optx.RESULTS.successful

    def step(self, step_size, state):
        return self.solve(state, self.eliminate(step_size, state))


class TrustRegionState(eqx.Module):
    step_size: Float[Array, ""]  # radius / initial_radius
    nu: Float[Array, ""]
    predicted: Float[Array, ""]  # model cost change of the pending trial (set by the solver)


class CeresTrustRegion(optx.AbstractSearch):
    """Ceres's LM radius schedule: accept when the gain ratio exceeds 1e-3; on success
    radius /= max(1/3, 1 - (2 rho - 1)^3), on failure radius /= nu, nu *= 2."""

    min_relative_decrease: float = 1e-3
    max_step_size: float = 1e12

    def init(self, y, f_info_struct):
        return TrustRegionState(jnp.array(1.0), jnp.array(2.0), jnp.array(0.0))

    def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
        pred = state.predicted
        actual = f_eval_info.as_min() - f_info.as_min()
        ok = jnp.isfinite(actual) & jnp.isfinite(pred) & (pred < 0)
        ratio = jnp.where(ok, actual / jnp.where(ok, pred, -1.0), -1.0)
        accept = first_step | (ok & (ratio > self.min_relative_decrease))
        grow = 1.0 / jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
        new_step = jnp.where(accept, jnp.minimum(state.step_size * grow, self.max_step_size),
                             state.step_size / state.nu)
        new_step = jnp.where(first_step, state.step_size, new_step)
        new_nu = jnp.where(accept, 2.0, 2.0 * state.nu)
        return (new_step, accept, optx.RESULTS.successful,
                TrustRegionState(new_step, new_nu, state.predicted))


class SchurLMState(eqx.Module):
    """Loop state: the point and residual of the last accepted step, the pending trial, the
    descent's blocks, the search state and the stop reason."""

    first_step: Bool[Array, ""]
    y_eval: Unknowns  # the pending trial point
    residual: tuple  # residual rows at the accepted point
    initial_cost: Float[Array, ""]  # cost at the start (evaluated by the first step)
    search_state: object
    descent_state: SchurDescentState
    terminate: Bool[Array, ""]
    termination: Int[Array, ""]  # a Termination code
    result: optx.RESULTS
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]


class Trial(eqx.Module):
    """The evaluated trial: its residual rows and the search's verdict."""

    f_eval: tuple
    step_size: Float[Array, ""]
    accept: Bool[Array, ""]
    search_result: optx.RESULTS
    search_state: object


class Linearization(eqx.Module):
    """The point the next step starts from (the trial if accepted, else the current point),
    its residual and normal equations."""

    y: Unknowns
    residual: tuple
    descent_state: SchurDescentState


def all_finite(tree) -> Bool[Array, ""]:
    """Whether every entry of every leaf of `tree` is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(tree)]))


def loop_fn(st: Structure):
    """The residual function the loop iterates on, optimistix's fn(y, args) -> (r, aux)."""
    return lambda y, data: (residual_fn(st, y, data), None)


def _cauchy_converged(rtol, atol, norm, y, y_diff, f, f_diff):
    """|dy| < atol + rtol |y| and |df| < atol + rtol |f| in `norm` (optimistix's test)."""
    ys = jax.tree_util.tree_map(lambda d, v: jnp.abs(d) / (atol + rtol * jnp.abs(v)), y_diff, y)
    fs = jax.tree_util.tree_map(lambda d, v: jnp.abs(d) / (atol + rtol * jnp.abs(v)), f_diff, f)
    return (norm(ys) < 1) & (norm(fs) < 1)


def _print_step(step, accepted, cost, step_norm, lam):
    # the last iteration has no next step (its norm comes out NaN): say so, not "nan"
    norm = f"{float(step_norm):.3e}" if np.isfinite(step_norm) else f"{'none':>9s}"
    print(f"  iter {int(step):4d}  cost {float(cost):.6e}  {'accepted' if accepted else 'rejected'}"
          f"  |next step| {norm}  lambda {float(lam):.3e}", flush=True)


class SchurLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg-Marquardt (or Gauss-Newton) with the Schur descent (see module docstring).
    rtol / atol: the Cauchy step/residual test (Ceres parameter_tolerance); ftol: relative
    cost decrease; gtol: gradient max-norm."""

    rtol: float
    atol: float
    norm: Callable
    descent: SchurDescent
    search: optx.AbstractSearch
    ftol: float = eqx.field(static=True)
    gtol: float = eqx.field(static=True)
    exact_linear_solve: bool = eqx.field(static=True)
    verbose: bool = eqx.field(static=True)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        residual = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), f_struct)
        return SchurLMState(
            first_step=jnp.array(True), y_eval=y, residual=residual,
            initial_cost=jnp.zeros((), jnp.result_type(*jax.tree_util.tree_leaves(f_struct))),
            search_state=self.search.init(y, None), descent_state=self.descent.init(y, None),
            terminate=jnp.array(False), termination=jnp.array(int(Termination.RUNNING)),
            result=optx.RESULTS.successful, num_steps=jnp.array(0),
            num_accepted_steps=jnp.array(0))

    def _predicted(self, y, state):
        d = jax.tree_util.tree_map(lambda a, b: a - b, state.y_eval, y)
        blocks = state.descent_state.blocks
        if self.exact_linear_solve:
            # the trial solved the damped system of the current step size exactly
            lam = self.descent.damping(state.search_state.step_size)
            return damped_model_reduction(self.descent.st, blocks, d, lam)
        return model_reduction(self.descent.st, blocks, self.descent.data, d)

    # One step is four phases (evaluate, accept_trial or reject_trial, descend, advance):
    # `step` composes them in one program (the jitted loop of `run_solve`), `ba.execution.stepped`
    # runs each as its own executable under a host loop.

    def evaluate(self, fn, y, args, state: SchurLMState) -> Trial:
        """The residual at the pending trial point and the search's verdict on it."""
        f_eval, _ = fn(state.y_eval, args)
        f_eval_info = optx.FunctionInfo.Residual(f_eval)
        f_info = optx.FunctionInfo.Residual(state.residual)
        search_state = state.search_state
        if isinstance(search_state, TrustRegionState):
            search_state = TrustRegionState(search_state.step_size, search_state.nu,
                                            self._predicted(y, state))
        step_size, accept, search_result, search_state = self.search.step(
            state.first_step, y, state.y_eval, f_info, f_eval_info, search_state)
        return Trial(f_eval=f_eval, step_size=step_size, accept=accept,
                     search_result=search_result, search_state=search_state)

    def accept_trial(self, state: SchurLMState, trial: Trial, linearized=None) -> Linearization:
        """Move to the trial point: the normal equations there (linearized: the terms'
        rows linearised there, `SchurDescent.linearize_terms`, where the caller has them)."""
        ds = self.descent.query(state.y_eval, optx.FunctionInfo.Residual(trial.f_eval),
                                state.descent_state, linearized)
        return Linearization(y=state.y_eval, residual=trial.f_eval, descent_state=ds)

    @staticmethod
    def reject_trial(y, state: SchurLMState) -> Linearization:
        """Stay at y (its normal equations are kept)."""
        return Linearization(y=y, residual=state.residual, descent_state=state.descent_state)

    def descend(self, trial: Trial, lin: Linearization):
        """The next trial step from lin's blocks: (y_diff, descent result)."""
        return self.descent.step(trial.step_size, lin.descent_state)

    def advance(self, y, state: SchurLMState, trial: Trial, lin: Linearization, y_diff,
                descent_result):
        """The next trial point and the stopping rules (y: the point the step started
        from). Returns (y, state) as `step` does."""
        step_size, accept = trial.step_size, trial.accept
        search_state, descent_state, residual = trial.search_state, lin.descent_state, lin.residual
        y_eval = jax.tree_util.tree_map(lambda a, b: a + b, lin.y, y_diff)
        result = optx.RESULTS.where(trial.search_result == optx.RESULTS.successful,
                                    descent_result, trial.search_result)

        # Ceres's stopping rules on top of the Cauchy test
        took = accept & ~state.first_step
        cost_old, cost_new = cost_of(state.residual), cost_of(residual)
        f_stop = took & (cost_old - cost_new <= self.ftol * cost_old)
        g_stop = accept & (descent_state.blocks.gmax <= self.gtol)
        # the Cauchy test of an accepted move (from y to the trial point)
        x_stop = accept & _cauchy_converged(
            self.rtol, self.atol, self.norm, state.y_eval,
            jax.tree_util.tree_map(lambda a, b: a - b, state.y_eval, y), trial.f_eval,
            jax.tree_util.tree_map(lambda a, b: a - b, trial.f_eval, state.residual))
        leaves = jax.tree_util.tree_leaves(y_eval)
        trial_finite = all_finite(y_eval)
        if self.descent.gauss_newton:
            r_stop = jnp.array(False)
            nonfinite = ~trial_finite | ~jnp.isfinite(cost_new)
        else:
            r_stop = self.descent.initial_radius * search_state.step_size < MIN_RADIUS
            nonfinite = (r_stop & ~trial_finite) | (accept & ~jnp.isfinite(cost_new))
        code = state.termination
        for flag, reason in ((r_stop, Termination.RADIUS), (x_stop, Termination.XTOL),
                             (g_stop, Termination.GTOL), (f_stop, Termination.FTOL)):
            code = jnp.where(flag & (code == Termination.RUNNING), int(reason), code)
        code = jnp.where(nonfinite, int(Termination.NONFINITE), code)
        result = optx.RESULTS.where(nonfinite, optx.RESULTS.nonfinite, result)
        if self.verbose:
            step_norm = jnp.sqrt(sum(jnp.sum((a - b) ** 2) for a, b in zip(
                leaves, jax.tree_util.tree_leaves(lin.y))))
            jax.debug.callback(_print_step, state.num_steps, took, cost_new, step_norm,
                               self.descent.damping(step_size), ordered=True)
        new_state = SchurLMState(
            first_step=jnp.array(False), y_eval=y_eval, residual=residual,
            initial_cost=jnp.where(state.first_step, cost_of(trial.f_eval), state.initial_cost),
            search_state=search_state, descent_state=descent_state,
            terminate=x_stop | f_stop | g_stop | r_stop | nonfinite, termination=code,
            result=result, num_steps=state.num_steps + 1,
            num_accepted_steps=state.num_accepted_steps + jnp.where(accept, 1, 0))
        return lin.y, new_state

    def step(self, fn, y, args, options, state, tags):
        trial = self.evaluate(fn, y, args, state)
        lin = jax.lax.cond(trial.accept, lambda: self.accept_trial(state, trial),
                           lambda: self.reject_trial(y, state))
        y_new, new_state = self.advance(y, state, trial, lin, *self.descend(trial, lin))
        return y_new, new_state, None

    def terminate(self, fn, y, args, options, state, tags):
        return state.terminate, state.result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def make_linear_solver(st: Structure, options) -> lx.AbstractLinearSolver:
    """The lineax solver of the plan's reduced camera system (`Structure.linear_solver`)."""
    if st.linear_solver == "dense_cholesky":
        return lx.Cholesky()
    if st.linear_solver == "banded_cholesky":
        return BandedCholesky()
    if st.linear_solver == "sparse_cholesky":
        from .sparse import SparseCholesky

        return SparseCholesky()
    return SchurJacobiPCG(eta=float(options.pcg_eta), max_steps=int(options.pcg_max_iterations))


def make_solver(st: Structure, data: ProblemData, options) -> SchurLevenbergMarquardt:
    """The solver for a plan's structure and SolveOptions."""
    gn = options.method == "gn"
    search = optx.LearningRate(1.0) if gn else CeresTrustRegion()
    descent = SchurDescent(st=st, data=data, linear_solver=make_linear_solver(st, options),
                           initial_radius=float(options.initial_radius), gauss_newton=gn)
    return SchurLevenbergMarquardt(
        rtol=float(options.xtol), atol=float(options.xtol), norm=optx.max_norm, descent=descent,
        search=search, ftol=float(options.ftol), gtol=float(options.gtol),
        exact_linear_solve=st.linear_solver != "pcg", verbose=bool(options.verbose))


def run_solve(st: Structure, options, data: ProblemData):
    """The whole solve for one problem (pure; jit- and vmap-able): a `SolveOutput` without
    the solution's parameters (`data.solution` fills them)."""
    from .solve_output import SolveOutput

    y0 = initial_unknowns(st, data)
    fn = loop_fn(st)
    solver = make_solver(st, data, options)
    # +1: the first step evaluates the start (no trial step)
    sol = optx.least_squares(fn, solver, y0, args=data, max_steps=options.max_steps + 1,
                             has_aux=True, throw=False)
    # the costs of the start and of sol.value come from residuals the loop evaluated (a second
    # evaluation here would put two more copies of every residual kernel in the program)
    return SolveOutput(y=sol.value, initial_cost=sol.state.initial_cost,
                       final_cost=cost_of(sol.state.residual),
                       num_steps=sol.stats["num_steps"],
                       num_accepted=sol.state.num_accepted_steps,
                       termination=sol.state.termination,
                       max_steps_reached=sol.result == optx.RESULTS.nonlinear_max_steps_reached,
                       nonfinite=sol.result == optx.RESULTS.nonfinite,
                       successful=sol.result == optx.RESULTS.successful)
