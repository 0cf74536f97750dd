"""CHOLMOD through sparsax (the drop-in `benchmarks/_cholmod_dropin.py` evaluates) solves the reduced camera system like numpy,
like the dense Cholesky and like jaxcal's own host sparse Cholesky, returns NaNs on a matrix
that is not positive definite, and its selected inverse equals the dense inverse on S's
pattern."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import pytest

pytest.importorskip("sparsax")

import jaxcal.ba as ba  # noqa: E402
from benchmarks import _cholmod_dropin as cholmod  # noqa: E402
from jaxcal.ba import linear, lm, normal, sparse  # noqa: E402
from jaxcal.ba.adjustment import problem_data  # noqa: E402
from jaxcal.ba.data import initial_unknowns  # noqa: E402
from jaxcal.ba.plan import analyze  # noqa: E402
from tests.ba.synth import random_block_spd, shuffled_collection  # noqa: E402


def _random_spd_coo(seed, sizes, density=0.08):
    """A random SPD matrix of supervariable blocks and its lower triangle as COO triplets,
    each entry once, a random half of the off-diagonal ones in the (c, r) orientation (as
    ReducedCameraSystem.coo() emits them), some split into two summed duplicates."""
    A, rng = random_block_spd(seed, sizes, density)
    r, c = np.nonzero(np.tril(A))
    v = A[r, c]
    flip = (rng.random(len(r)) < 0.5) & (r != c)
    r, c = np.where(flip, c, r), np.where(flip, r, c)
    dup = rng.random(len(r)) < 0.2  # split into two summed halves
    r = np.concatenate([r, r[dup]]).astype(np.int32)
    c = np.concatenate([c, c[dup]]).astype(np.int32)
    v = np.concatenate([np.where(dup, 0.5 * v, v), 0.5 * v[dup]])
    return A, r, c, v


@pytest.mark.parametrize("sizes", [[9] * 40 + [18] * 5, [6] * 30 + [3] * 12, [5] * 20 + [7] * 20])
def test_cholmod_solves_like_numpy_and_the_host_sparse_cholesky(sizes):
    A, r, c, v = _random_spd_coo(len(sizes), sizes)
    b = np.random.default_rng(1).normal(size=A.shape[0])
    ref = np.linalg.solve(A, b)
    x = cholmod._host_solve(np.minimum(r, c), np.maximum(r, c), v, b)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    ours = sparse.SymbolicCholesky(A.shape[0], r, c).solve(v, b)
    np.testing.assert_allclose(x, ours, rtol=0, atol=1e-10 * np.abs(ref).max())
    # the lineax entry point, under jit and under vmap (two right-hand sides)
    solve = jax.jit(lambda vals, rhs: cholmod.CholmodCholesky().compute(
        (jnp.asarray(r), jnp.asarray(c), vals), rhs, {}))
    xj, result, _ = solve(jnp.asarray(v), jnp.asarray(b))
    assert result == lx.RESULTS.successful
    np.testing.assert_allclose(xj, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    bs = np.stack([b, 2 * b + 1])
    xs, _, _ = jax.vmap(solve, in_axes=(None, 0))(jnp.asarray(v), jnp.asarray(bs))
    np.testing.assert_allclose(xs, np.linalg.solve(A, bs.T).T, rtol=0,
                               atol=1e-10 * np.abs(xs).max())


def test_failure_returns_nan():
    # an indefinite 2 x 2 matrix and a non-finite one: NaNs (the LM trial is then rejected),
    # no exception
    rows = np.array([0, 1, 1], np.int32)
    cols = np.array([0, 1, 0], np.int32)
    up = (np.minimum(rows, cols), np.maximum(rows, cols))
    assert np.all(np.isnan(cholmod._host_solve(*up, np.array([1.0, 1.0, 2.0]), np.ones(2))))
    assert np.all(np.isnan(cholmod._host_solve(*up, np.array([1.0, np.nan, 0.0]), np.ones(2))))
    x = cholmod._host_solve(*up, np.array([2.0, 2.0, 1.0]), np.array([3.0, 3.0]))
    np.testing.assert_allclose(x, [1.0, 1.0], rtol=1e-14)
    x, result, _ = jax.jit(lambda v: cholmod.CholmodCholesky().compute(
        (jnp.asarray(rows), jnp.asarray(cols), v), jnp.ones(2), {}))(jnp.array([1.0, 1.0, 2.0]))
    assert np.all(np.isnan(x)) and result == lx.RESULTS.singular


def test_selected_inverse_equals_the_dense_inverse_on_the_pattern():
    A, r, c, v = _random_spd_coo(7, [9] * 30 + [6] * 6)
    z = cholmod.selected_inverse(A.shape[0], r, c, v)
    inv = np.linalg.inv(A)
    d = np.sqrt(np.diag(inv))
    # every diagonal block (a camera's covariance) is on S's pattern
    np.testing.assert_array_less(np.abs(z - inv[r, c]) / (d[r] * d[c]), 1e-8)


@pytest.fixture(scope="module")
def collection():
    """An unordered collection: the synthetic sequence with its cameras shuffled."""
    return shuffled_collection()


def test_cholmod_step_equals_dense_and_host_sparse_steps(collection):
    opts = ba.SolveOptions(linear_solver="sparse_cholesky", covariance=False)
    plan = analyze(collection, ba.Refine(), ba.Gauge.free(), opts)
    sts = plan.structure
    std = dataclasses.replace(sts, linear_solver="dense_cholesky")
    solvers = {"dense": (std, lm.make_linear_solver(std, opts)),
               "sparse": (sts, sparse.SparseCholesky()),
               "cholmod": (sts, cholmod.CholmodCholesky())}
    steps = {k: jax.jit(lambda b, d, lam, st=st, s=s: linear.schur_step(st, b, d, lam, s))
             for k, (st, s) in solvers.items()}
    data = problem_data(plan, collection)
    blocks = normal.normal_blocks(std, initial_unknowns(std, data), data, data.pose_mask)
    for lam in (1e-4, 1.0):
        dc0, dp0 = steps["dense"](blocks, data, lam)
        for k in ("sparse", "cholmod"):
            dc1, dp1 = steps[k](blocks, data, lam)
            np.testing.assert_allclose(dc1, dc0, rtol=0, atol=1e-9 * float(np.abs(dc0).max()))
            np.testing.assert_allclose(dp1, dp0, rtol=0, atol=1e-9 * float(np.abs(dp0).max()))


def test_sparsax_cache_stays_bounded():
    import sparsax_cpp

    for n in range(3, 3 + 3 * cholmod.CACHE_SIZE):
        r = np.arange(n, dtype=np.int32)
        np.testing.assert_allclose(cholmod._host_solve(r, r, np.full(n, 2.0), np.ones(n)), 0.5)
        assert sparsax_cpp.cache_size() <= cholmod.CACHE_SIZE
