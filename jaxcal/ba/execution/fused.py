"""The one-executable solve: `lm.run_solve`'s optimistix loop (and the covariance) compiled
whole, once per (structure, options, input shapes)."""

from __future__ import annotations

import time

import jax

from ...runtime.blas import blas_threads
from ...runtime.executables import compiled
from ..config import SolveOptions
from ..covariance import covariance_inverse, posterior_covariance, posterior_covariance_parts
from ..data import ProblemData, solution
from ..lm import run_solve
from ..plan import Structure
from ..solve_output import CovarianceOutput, SolveOutput


def solve_fn(st: Structure, options: SolveOptions, data: ProblemData) -> SolveOutput:
    """The Levenberg-Marquardt solve and the problem's parameters at its solution."""
    out = run_solve(st, options, data)
    return out.with_solution(solution(st, out.y, data))


def covariance_fn(st: Structure, options: SolveOptions, y, data: ProblemData,
                  cost) -> CovarianceOutput:
    """The posterior covariance, or on the selected-inverse path its compiled part
    (`ba.covariance.finish_selected` completes it on the host)."""
    if covariance_inverse(st, options) == "selected":
        return posterior_covariance_parts(st, y, data, cost)
    return posterior_covariance(st, y, data, cost)


def core_fn(st: Structure, options: SolveOptions, data: ProblemData) -> SolveOutput:
    """Solve and, with `options.covariance`, the posterior covariance: one pure function."""
    out = solve_fn(st, options, data)
    if options.covariance and st.n_c:
        out = out.with_covariance(posterior_covariance(st, out.y, data, out.final_cost))
    return out


JITTED = {"solve": jax.jit(solve_fn, static_argnums=(0, 1)),
          "covariance": jax.jit(covariance_fn, static_argnums=(0, 1)),
          "core": jax.jit(core_fn, static_argnums=(0, 1))}


def run(what: str, st: Structure, options: SolveOptions, *args):
    """JITTED[what](st, options, *args) compiled ahead of time on first use; returns
    (out, compile_s, run_s)."""
    exe, compile_s = compiled(what, JITTED[what], st, options, *args)
    t0 = time.perf_counter()
    with blas_threads(1):  # OpenBLAS's spinning workers would take a core from XLA
        out = jax.block_until_ready(exe(*args))
    return out, compile_s, time.perf_counter() - t0
