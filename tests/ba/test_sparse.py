"""The host supernodal Cholesky (linear_solver="sparse_cholesky") gives the dense Cholesky's
step, solve and Monte Carlo batch; its symbolic analysis is cached per sparsity pattern."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba import linear, lm, normal, ordering, sparse
from jaxcal.ba.adjustment import problem_data
from jaxcal.ba.data import initial_unknowns
from jaxcal.ba.plan import analyze
from tests.ba.synth import make_block, shuffled_collection


@pytest.fixture(scope="module")
def collection():
    """An unordered collection: the synthetic sequence with its cameras shuffled."""
    return shuffled_collection()


def test_sparse_cholesky_step_equals_dense_cholesky_step(collection, monkeypatch):
    # both gauges share one Structure (free/fixed is data), so one compile of each step
    opts = ba.SolveOptions(linear_solver="sparse_cholesky", covariance=False)
    steps = {}
    for gauge in ("free", "first_pose_and_scale"):
        plan = analyze(collection, ba.Refine(), getattr(ba.Gauge, gauge)(), opts)
        sts = plan.structure
        assert sts.linear_solver == "sparse_cholesky"
        st = dataclasses.replace(sts, linear_solver="dense_cholesky")
        if not steps:
            sp = lm.make_linear_solver(sts, opts)
            assert isinstance(sp, sparse.SparseCholesky)
            dense = lm.make_linear_solver(st, opts)
            steps["dense"] = jax.jit(lambda b, d, lam: linear.schur_step(st, b, d, lam, dense))
            steps["sparse"] = jax.jit(lambda b, d, lam: linear.schur_step(sts, b, d, lam, sp))
        data = problem_data(plan, collection)
        blocks = normal.normal_blocks(st, initial_unknowns(st, data), data, data.pose_mask)
        # default amalgamation, and fundamental supernodes only (many fronts, deep
        # extend-add chains)
        for relax in (ordering.NRELAX, (0, 0, 0)):
            monkeypatch.setattr(ordering, "NRELAX", relax)
            sparse._CACHE.clear()
            for lam in (1e-4, 1.0):
                dc0, dp0 = steps["dense"](blocks, data, lam)
                dc1, dp1 = steps["sparse"](blocks, data, lam)
                np.testing.assert_allclose(dc1, dc0, rtol=0, atol=1e-9 * float(np.abs(dc0).max()))
                np.testing.assert_allclose(dp1, dp0, rtol=0, atol=1e-9 * float(np.abs(dp0).max()))
            # one pattern, one symbolic analysis for both damping values
            assert len(sparse._CACHE) == 1
            an = next(iter(sparse._CACHE.values()))
            # a BAL image's 6 + 3 columns are one supervariable (images with identical
            # neighbours merge too)
            assert 10 <= an.num_nodes <= 30
            assert an.num_supernodes >= (8 if relax == (0, 0, 0) else 2)


def test_host_solve_failure_returns_nan():
    # an indefinite 2 x 2 matrix: NaNs (the LM trial is then rejected), no exception
    # (each entry once, either orientation, as ReducedCameraSystem.coo() emits them)
    rows = np.array([0, 1, 1], np.int32)
    cols = np.array([0, 1, 0], np.int32)
    x = sparse._host_solve(rows, cols, np.array([1.0, 1.0, 2.0]), np.ones(2))
    assert np.all(np.isnan(x))
    x = sparse._host_solve(rows, cols, np.array([2.0, 2.0, 1.0]), np.array([3.0, 3.0]))
    np.testing.assert_allclose(x, [1.0, 1.0], rtol=1e-14)


@pytest.fixture(scope="module")
def gcp_block():
    return make_block(seed=1, n_img=8, n_pt=100, noise_px=0.5, n_gcp=6, n_check=4)


def test_solve_sparse_cholesky_equals_dense_cholesky(gcp_block):
    _, start = gcp_block
    res = {}
    for ls in ("dense_cholesky", "sparse_cholesky"):
        res[ls] = ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.controlled(),
                           options=ba.SolveOptions(linear_solver=ls, covariance=False))
    d, s = res["dense_cholesky"], res["sparse_cholesky"]
    assert s.summary.linear_solver == "sparse_cholesky"
    assert np.isclose(s.summary.final_cost, d.summary.final_cost, rtol=1e-9)
    for name in ("intrinsics", "translation", "quat_wxyz", "points"):
        a, b = getattr(s.problem, name), getattr(d.problem, name)
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-7 * float(np.abs(b).max()))


@pytest.mark.slow  # 8 s: CI time
def test_sparse_cholesky_under_vmap(gcp_block):
    truth, start = gcp_block
    exact, _ = make_block(seed=1, n_img=8, n_pt=100, noise_px=0.0, n_gcp=6, n_check=4,
                          perturb=False)
    opts = ba.SolveOptions(linear_solver="sparse_cholesky", covariance=False)
    core = ba.make_core(start, ba.Refine(), ba.Gauge.controlled(), opts)
    rng = np.random.default_rng(5)
    px = exact.obs_pixels[None] + 0.5 * rng.standard_normal((2,) + exact.obs_pixels.shape)
    batched, axes = core.batch([start.replace(obs_pixels=p) for p in px])
    out = jax.vmap(core, in_axes=(axes,))(batched)
    assert np.all(np.asarray(out["successful"]))
    for i in range(2):
        single = ba.solve(start.replace(obs_pixels=px[i]), refine=ba.Refine(),
                          gauge=ba.Gauge.controlled(),
                          options=ba.SolveOptions(linear_solver="dense_cholesky",
                                                  covariance=False))
        assert np.isclose(float(out["final_cost"][i]), single.summary.final_cost, rtol=1e-9)
        np.testing.assert_allclose(out["intrinsics"][i], single.problem.intrinsics, rtol=1e-7)


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_coo_triplets_sum_to_the_dense_reduced_camera_matrix():
    """coo() (each contribution once, either orientation) summed symmetrically equals
    as_matrix(), with shared intrinsics (pairs of images share columns) and camera-side
    prior terms (position and intrinsic priors)."""
    import jax.numpy as jnp

    from tests.ba.synth import make_block

    _, p = make_block(seed=3, n_img=6, n_pt=30, noise_px=0.5, n_gcp=4)
    from jaxcal.ba.gauge import projection_centres
    C = projection_centres(p.quat_wxyz, p.translation)
    p = p.replace(position_prior_xyz=C, position_prior_sigma=np.full(C.shape, 0.05),
                  intrinsic_prior_mean=p.intrinsics.copy(),
                  intrinsic_prior_cov=np.diag([25.0, 9.0, 9.0, 1e-2, 1e-2])[None])
    opts = ba.SolveOptions(linear_solver="sparse_cholesky")
    plan = analyze(p, ba.Refine(), ba.Gauge.controlled(), opts)
    st = plan.structure
    data = problem_data(plan, p)
    b = normal.normal_blocks(st, initial_unknowns(st, data), data, data.pose_mask)
    lam = jnp.asarray(1e-2)
    from jaxcal.ba import _kernels as K
    Vinv = K.inv3(b.V + lam * jax.vmap(jnp.diag)(b.Dp))
    op = linear.ReducedCameraSystem(blocks=b, Vinv=Vinv, lam=lam, data=data, st=st)
    r, c, v = (np.asarray(a) for a in op.coo())
    S = np.zeros((st.n_c, st.n_c))
    np.add.at(S, (r, c), v)
    S = np.tril(S) + np.triu(S, 1).T  # (r, c) and (c, r) are one entry
    S = S + np.tril(S, -1).T
    np.testing.assert_allclose(S, np.asarray(op.as_matrix()), rtol=1e-12,
                               atol=1e-12 * np.abs(S).max())


@pytest.mark.parametrize("sizes", [[9] * 40 + [18] * 5, [6] * 30 + [3] * 12, [5] * 20 + [7] * 20])
def test_symbolic_cholesky_solves_like_numpy_with_block_and_elementwise_extend_add(sizes):
    """The host factorisation on a random SPD matrix of supervariable blocks (numpy only):
    node widths with a common factor g > 1 take the g x g block extend-add, coprime widths
    the element-wise one; both equal np.linalg.solve and each other."""
    rng = np.random.default_rng(len(sizes))
    starts = np.concatenate([[0], np.cumsum(sizes)])
    n = int(starts[-1])
    B = np.zeros((n, n))
    for i in range(len(sizes)):
        for j in range(i, len(sizes)):
            if i == j or rng.random() < 0.06:
                blk = rng.normal(size=(sizes[i], sizes[j]))
                B[starts[i]:starts[i + 1], starts[j]:starts[j + 1]] = blk
                B[starts[j]:starts[j + 1], starts[i]:starts[i + 1]] = blk.T
    A = B @ B.T + 0.1 * n * np.eye(n)
    r, c = np.nonzero(np.tril(A))
    sym = sparse.SymbolicCholesky(n, r, c)
    assert sym.g == int(np.gcd.reduce(sizes)) if np.gcd.reduce(sizes) > 1 else sym.g == 0
    b = rng.normal(size=n)
    ref = np.linalg.solve(A, b)
    x = sym.solve(A[r, c], b)
    g, sym.g = sym.g, 0
    x0 = sym.solve(A[r, c], b)
    sym.g = g
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(x, x0, rtol=0, atol=1e-13 * np.abs(ref).max())
