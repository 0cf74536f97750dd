"""The banded (block-tridiagonal, reverse Cuthill-McKee ordered) Cholesky of the reduced camera
system gives the same damped step as the dense Cholesky, on a sequential synthetic BAL block
whose camera graph is banded (each camera sees a window of neighbours)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba import linear, lm, normal
from jaxcal.ba.adjustment import problem_data
from jaxcal.ba.data import initial_unknowns
from jaxcal.ba.plan import analyze


@pytest.fixture(scope="module")
def sequence():
    from benchmarks.bal import ARRAY_KEYS
    from benchmarks.synthetic_bal import make_synthetic_bal
    from jaxcal.io.bal import problem_from_bal_arrays

    arrays = make_synthetic_bal(30, 600, 1800, seed=3)
    return problem_from_bal_arrays(*(arrays[k] for k in ARRAY_KEYS))


@functools.lru_cache
def _compiled(st, stb, opts):
    """The jitted normal blocks and the dense and banded damped steps (lam an argument, not a
    closed-over constant): both gauges and both lam share these compiles when their
    structures agree."""
    dense, banded = lm.make_linear_solver(st, opts), lm.make_linear_solver(stb, opts)
    return (jax.jit(lambda y, d: normal.normal_blocks(st, y, d, d.pose_mask)),
            jax.jit(lambda b, d, lam: linear.schur_step(st, b, d, lam, dense)),
            jax.jit(lambda b, d, lam: linear.schur_step(stb, b, d, lam, banded)))


@pytest.mark.parametrize("gauge", ["free", "first_pose_and_scale"])
def test_banded_cholesky_step_equals_dense_cholesky_step(sequence, gauge):
    g = getattr(ba.Gauge, gauge)()
    opts = ba.SolveOptions(linear_solver="banded_cholesky", covariance=False)
    plan = analyze(sequence, ba.Refine(), g, opts)
    stb = plan.structure
    assert stb.linear_solver == "banded_cholesky"
    assert -(-stb.n_c // stb.band) >= 3  # several blocks: the off-diagonal recursion is exercised
    st = dataclasses.replace(stb, band=0, linear_solver="dense_cholesky")
    data = problem_data(plan, sequence)
    y0 = initial_unknowns(st, data)
    assert isinstance(lm.make_linear_solver(stb, opts), linear.BandedCholesky)
    blocks_fn, dense_step, banded_step = _compiled(st, stb, opts)
    blocks = blocks_fn(y0, data)
    for lam in (1e-4, 1.0):
        dc0, dp0 = dense_step(blocks, data, lam)
        dc1, dp1 = banded_step(blocks, data, lam)
        np.testing.assert_allclose(dc1, dc0, rtol=0, atol=1e-9 * float(np.abs(dc0).max()))
        np.testing.assert_allclose(dp1, dp0, rtol=0, atol=1e-9 * float(np.abs(dp0).max()))
