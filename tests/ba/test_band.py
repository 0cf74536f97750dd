"""The banded (block-tridiagonal, reverse Cuthill-McKee ordered) Cholesky of the reduced camera
system gives the same damped step as the dense Cholesky, on a sequential synthetic BAL block
whose camera graph is banded (each camera sees a window of neighbours)."""

from __future__ import annotations

import dataclasses
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba import _layout, _schur

solve_mod = importlib.import_module("jaxcal.ba.solve")


@pytest.fixture(scope="module")
def sequence():
    from benchmarks.bal import ARRAY_KEYS
    from benchmarks.synthetic_bal import make_synthetic_bal
    from jaxcal.io.bal import problem_from_bal_arrays

    arrays = make_synthetic_bal(30, 600, 1800, seed=3)
    return problem_from_bal_arrays(*(arrays[k] for k in ARRAY_KEYS))


@pytest.mark.parametrize("gauge", ["free", "first_pose_and_scale"])
def test_banded_cholesky_step_equals_dense_cholesky_step(sequence, gauge):
    g = getattr(ba.Gauge, gauge)()
    lay = _layout.make_layout(sequence, ba.Refine(), g,
                              ba.SolveOptions(linear_solver="cholesky", covariance=False))
    st = dataclasses.replace(lay.static, band=0)
    v = solve_mod._values(lay, sequence)
    bs, perm = _layout._band_ordering(st.n_c, np.asarray(v["img_cols"]), np.asarray(v["ip_a"]),
                                      np.asarray(v["ip_b"]), always=True)
    assert -(-st.n_c // bs) >= 3  # several blocks: the off-diagonal recursion is exercised
    stb = dataclasses.replace(st, band=bs)
    vb = dict(v, band_perm=jnp.asarray(perm, jnp.int32))
    y0 = _schur.initial_y(st, v)
    blocks = _schur.normal_blocks(st, y0, v, v["pose_mask"])
    for lam in (1e-4, 1.0):
        dc0, dp0 = jax.jit(lambda b, v: _schur.schur_step(st, b, v, lam))(blocks, v)
        dc1, dp1 = jax.jit(lambda b, v: _schur.schur_step(stb, b, v, lam))(blocks, vb)
        np.testing.assert_allclose(dc1, dc0, rtol=0, atol=1e-9 * float(jnp.abs(dc0).max()))
        np.testing.assert_allclose(dp1, dp0, rtol=0, atol=1e-9 * float(jnp.abs(dp0).max()))
