"""The host-stepped solve: `lm.SchurLevenbergMarquardt`'s loop driven from Python, with each
phase of a step compiled as its own executable (`SolveOptions(execution="stepped")`, the
default on one device).

Why: XLA:CPU's fusion emitters hold memory per kernel until a compile ends
(benchmarks/compile_memory.py), so a compile's peak memory grows with the kernels of one
executable. The one-executable loop of `lm.run_solve` (what `Core` jits and vmaps, and what a
sharded solve runs) has several times the kernels of the largest phase here (factor), and a
compile reuses the heap the one before it freed, so the solve's peak RSS is lower, most with
synchronous CPU dispatch (`jaxcal.runtime.x64.cpu_sync_dispatch`, what the CLI uses; python
-m benchmarks.bal measures it).

A step is `evaluate` (the residual at the trial and the search's verdict); on acceptance
`jacobians` (the terms' rows linearised at the trial) and `linearize` (their normal
equations); then the damped Schur step for the next trial in three parts, `eliminate` (the
points), `factor` (the dense reduced camera system; the other linear solvers factor inside
the next part) and `descend` (solve and back-substitute); and `advance` (the Cauchy test and
Ceres's stopping rules). These are the solver's own methods, the ones
`SchurLevenbergMarquardt.step` composes under `lax.cond`, so both drivers take the same steps
(tests/ba/test_stepped.py compares them). The host reads two scalars per step (accept,
stop); a rejected step runs no linearization. The phases trade a little dispatch time per
step for the memory; the new
state's blocks and residual are lin's, put back on the host rather than copied through
`advance`'s outputs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time

import jax
import optimistix as optx

from ...runtime.blas import blas_threads
from ...runtime.compile import compile_lowered, platform_of
from ...runtime.memory import trim_heap
from ...runtime import stored
from ..data import ProblemData, initial_unknowns, solution
from ...runtime.executables import cached
from ..lm import SchurLevenbergMarquardt, all_finite, loop_fn, make_solver
from ..normal import cost_of, residual_fn
from ..plan import Structure
from ..solve_output import SolveOutput


def _start(st: Structure, options, data: ProblemData):
    y0 = initial_unknowns(st, data)
    solver = make_solver(st, data, options)
    f_struct = jax.eval_shape(lambda: residual_fn(st, y0, data))
    return y0, solver.init(loop_fn(st), y0, data, None, f_struct, None, frozenset())


def _evaluate(st: Structure, options, data: ProblemData, y, state):
    return make_solver(st, data, options).evaluate(loop_fn(st), y, data, state)


def _jacobians(st: Structure, options, data: ProblemData, state):
    return make_solver(st, data, options).descent.linearize_terms(state.y_eval)


def _linearize(st: Structure, options, data: ProblemData, state, trial, blocks, linearized):
    # blocks (donated): the current normal equations, no longer needed once the new ones
    # exist; problems of >= normal.CHUNKED_MIN_OBS observations build W in the old W's
    # buffer, one W-sized buffer fewer at the solve's peak
    state = dataclasses.replace(state, descent_state=blocks)
    return make_solver(st, data, options).accept_trial(state, trial, linearized)


def _eliminate(st: Structure, options, data: ProblemData, trial, lin):
    return make_solver(st, data, options).descent.eliminate(trial.step_size, lin.descent_state)


def _factor(st: Structure, options, data: ProblemData, lin, red):
    return make_solver(st, data, options).descent.factor(lin.descent_state, red)


def _descend(st: Structure, options, data: ProblemData, lin, red, factor):
    return make_solver(st, data, options).descent.solve(lin.descent_state, red, factor)


def _advance(st: Structure, options, data: ProblemData, y, state, trial, lin, y_diff,
             descent_result):
    solver = make_solver(st, data, options)
    y_new, state = solver.advance(y, state, trial, lin, y_diff, descent_result)
    terminate, result = solver.terminate(loop_fn(st), y_new, data, None, state, frozenset())
    # as optimistix's loop: a non-finite iterate (the step's start point) fails the solve
    result = optx.RESULTS.where(all_finite(y), result, optx.RESULTS.nonfinite)
    # the new state's blocks and residual are lin's: the host puts them back (as outputs
    # they would be copied on every step and held beside lin's)
    state = dataclasses.replace(state, descent_state=None, residual=None)
    return state, terminate | (result != optx.RESULTS.successful), terminate, result


def factors_apart(st: Structure, options, data: ProblemData) -> bool:
    """Whether the reduced camera system is factored by a phase of its own."""
    return make_solver(st, data, options).descent.factors_apart


def _without_blocks(state):
    return dataclasses.replace(state, descent_state=None)


def _with_lin(state, lin):
    return dataclasses.replace(state, descent_state=lin.descent_state, residual=lin.residual)


def _finish(st: Structure, options, data: ProblemData, y, state, terminate, result):
    result = optx.RESULTS.where((result == optx.RESULTS.successful) & ~terminate,
                                optx.RESULTS.nonlinear_max_steps_reached, result)
    out = SolveOutput(y=y, initial_cost=state.initial_cost, final_cost=cost_of(state.residual),
                      num_steps=state.num_steps, num_accepted=state.num_accepted_steps,
                      termination=state.termination,
                      max_steps_reached=result == optx.RESULTS.nonlinear_max_steps_reached,
                      nonfinite=result == optx.RESULTS.nonfinite,
                      successful=result == optx.RESULTS.successful)
    return out.with_solution(solution(st, y, data))


def _flat_data(f):
    """f(st, options, data, *args) taking data as (treedef, leaves): a tuple of arrays is
    flattened in C++ on every call, ProblemData's many leaves through Python (slow per call)."""

    def g(st, options, treedef, leaves, *args):
        return f(st, options, jax.tree_util.tree_unflatten(treedef, leaves), *args)

    return g


# name: (function, donated argument indices); linearize keeps its unused arguments so that the
# donated blocks stay in its program and XLA writes the new blocks into them (without
# keep_unused, jit drops the blocks an unchunked linearisation never reads: nothing is
# aliased and the loop's peak memory is higher)
PHASES = {"start": (_start, ()), "evaluate": (_evaluate, ()), "jacobians": (_jacobians, ()),
          "linearize": (_linearize, (6,)), "eliminate": (_eliminate, ()),
          "factor": (_factor, ()), "descend": (_descend, ()), "advance": (_advance, ()),
          "finish": (_finish, ())}
ORDER = ("linearize", "factor", "jacobians", "evaluate", "advance", "descend", "eliminate",
         "start", "finish")  # largest first


def _phase_jits() -> dict:
    """Fresh jit wrappers of the phases, dropped once compiled: JAX's trace caches hold a
    function's jaxprs for as long as the function lives."""
    return {name: jax.jit(_flat_data(f), static_argnums=(0, 1, 2), donate_argnums=donate,
                          keep_unused=bool(donate))
            for name, (f, donate) in PHASES.items()}


def _compile_phases(st: Structure, options, data: ProblemData) -> dict:
    """Every phase traced once (each one's abstract outputs are the next one's arguments),
    then all compiled, largest first, before any runs: each compile reuses the heap the
    previous one freed, and the solve's buffers come after the last. Where JAX's persistent
    compilation cache is on, the set is also read from / written to disk (`jaxcal.runtime.stored`)."""
    leaves, treedef = jax.tree_util.tree_flatten(data)
    file_key = stored.key(st, options, treedef, leaves)
    exes = stored.load(file_key) if file_key else None
    if exes is not None:
        return exes
    traced = {}
    jits = _phase_jits()

    def trace(name, *args):
        traced[name] = jits[name].trace(st, options, treedef, tuple(leaves), *args)
        return traced[name].out_info

    y, state = trace("start")
    trial = trace("evaluate", y, state)
    linearized = trace("jacobians", _without_blocks(state))
    lin = trace("linearize", _without_blocks(state), trial, state.descent_state, linearized)
    red = trace("eliminate", trial, lin)
    factor = trace("factor", lin, red) if factors_apart(st, options, data) else None
    y_diff, descent_result = trace("descend", lin, red, factor)
    state, _, terminate, result = trace("advance", y, _without_blocks(state), trial, lin,
                                        y_diff, descent_result)
    trace("finish", lin.y, _with_lin(state, lin), terminate, result)
    jits.clear()  # (the traced phases below go one by one)
    exes, platform = {}, platform_of(leaves)
    for phase in (n for n in ORDER if n in traced):
        exes[phase] = compile_lowered(traced.pop(phase).lower(), platform)
        trim_heap()  # the compiler's freed heap, before the next compile
    if file_key:
        stored.save(file_key, exes)
    return exes


_PROFILE: list = []  # the innermost `profile_phases` record, while one is open


@contextlib.contextmanager
def profile_phases():
    """Within the block, every stepped solve waits for each phase's result and adds its wall
    time (s) and call count to the yielded dict {phase: [seconds, calls]}: the per-phase
    profile of a step (benchmarks/step_profile.py). The waits cost a little overlap, so
    solve times inside the block are not the solver's."""
    rec: dict = {}
    _PROFILE.append(rec)
    try:
        yield rec
    finally:
        _PROFILE.remove(rec)


def run_stepped(st: Structure, options, data: ProblemData):
    """The solve of `lm.run_solve` (same outputs, plus the problem's parameters at the
    solution) with a host loop over per-phase executables, compiled once per (structure,
    options, input shapes). Returns (out, compile_s, run_s)."""
    exes, compile_s = cached("stepped", _compile_phases, st, options, data)
    leaves = tuple(jax.tree_util.tree_leaves(data))

    rec = _PROFILE[-1] if _PROFILE else None

    def call(name, *args):
        if rec is None:
            return exes[name](leaves, *args)
        t = time.perf_counter()
        out = jax.block_until_ready(exes[name](leaves, *args))
        entry = rec.setdefault(name, [0.0, 0])
        entry[0] += time.perf_counter() - t
        entry[1] += 1
        return out

    # the plan's and the last result's freed host temporaries, before the loop's buffers
    # (without the trim a repeated solve's loop peaks higher)
    trim_heap()
    t0 = time.perf_counter()
    with blas_threads(1):  # OpenBLAS's spinning workers would take a core from XLA
        y, state = call("start")
        terminate = result = None
        for _ in range(options.max_steps + 1):  # +1: the first step evaluates the start
            trial = call("evaluate", y, state)
            if bool(trial.accept):
                linearized = call("jacobians", _without_blocks(state))
                lin = call("linearize", _without_blocks(state), trial, state.descent_state,
                           linearized)
                del linearized
            else:
                lin = SchurLevenbergMarquardt.reject_trial(y, state)
            red = call("eliminate", trial, lin)
            factor = call("factor", lin, red) if "factor" in exes else None
            y_diff, descent_result = call("descend", lin, red, factor)
            del red, factor
            state, stop, terminate, result = call("advance", y, _without_blocks(state), trial,
                                                  lin, y_diff, descent_result)
            y, state = lin.y, _with_lin(state, lin)
            if bool(stop):
                break
        out = jax.block_until_ready(call("finish", y, state, terminate, result))
    del y, state, trial, lin
    trim_heap()  # the loop's freed buffers, before the caller's next solve
    return out, compile_s, time.perf_counter() - t0
