"""Large problems linearise the reprojection term in chunks (normal.CHUNKED_MIN_OBS): the
same block normal equations as the whole-array form (to rounding), with held points, GCPs,
a robust loss and a last chunk that overlaps the one before it; and the same solve.
Also: the memory-lean track-pair construction equals the all-pairs one."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba import normal
from jaxcal.ba.adjustment import problem_data
from jaxcal.ba.data import initial_unknowns
from jaxcal.ba.plan import analyze, track_pairs
from tests.ba.synth import make_block


@pytest.fixture(scope="module")
def gcp_block():
    return make_block(seed=1, n_img=8, n_pt=100, noise_px=0.5, n_gcp=6, n_check=4)


def _blocks(problem, options, refine=ba.Refine()):
    plan = analyze(problem, refine, ba.Gauge.controlled(), options)
    data = problem_data(plan, problem)
    st = plan.structure
    y = initial_unknowns(st, data)
    return jax.jit(lambda y, d: normal.normal_blocks(st, y, d, d.pose_mask))(y, data)


@pytest.mark.parametrize("loss", ["trivial", "huber"])
def test_chunked_normal_blocks_equal_whole_array_ones(gcp_block, monkeypatch, loss):
    _, start = gcp_block
    opts = ba.SolveOptions(linear_solver="dense_cholesky", covariance=False, loss=loss)
    refine = ba.Refine(fixed_points=(0, 3, 7))  # held points: W rows zero, V identity
    want = _blocks(start, opts, refine)
    monkeypatch.setattr(normal, "CHUNKED_MIN_OBS", 0)
    monkeypatch.setattr(normal, "OBS_CHUNK", 97)  # n_obs % 97 != 0: the last chunk overlaps
    assert start.num_observations % 97
    got = _blocks(start, opts, refine)
    for name in ("W", "U_img", "V", "gc", "gp", "diag_c", "cmask", "gmax"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(float(np.abs(b).max()), 1.0),
                                   err_msg=name)
    np.testing.assert_array_equal(np.asarray(got.active), np.asarray(want.active))
    assert not np.asarray(got.active)[[0, 3, 7]].any()


def test_chunked_solve_equals_whole_array_solve(gcp_block, monkeypatch):
    _, start = gcp_block
    opts = ba.SolveOptions(linear_solver="sparse_cholesky", covariance=False)
    want = ba.solve(start, gauge=ba.Gauge.controlled(), options=opts)
    monkeypatch.setattr(normal, "CHUNKED_MIN_OBS", 0)
    monkeypatch.setattr(normal, "OBS_CHUNK", 256)
    got = ba.solve(start, gauge=ba.Gauge.controlled(), options=opts)
    assert np.isclose(got.summary.final_cost, want.summary.final_cost, rtol=1e-9)
    for name in ("intrinsics", "translation", "points"):
        a, b = getattr(got.problem, name), getattr(want.problem, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-8 * float(np.abs(b).max()))


def _all_pairs(obs_pt, n_pt, obs_img):
    """The reference: every (a, b) of a track at once, then a stable sort by image pair."""
    pairs = [(a, b) for p in range(n_pt) for a in np.flatnonzero(obs_pt == p)
             for b in np.flatnonzero(obs_pt == p) if a != b and obs_img[a] <= obs_img[b]]
    a, b = (np.array(x, np.int64) for x in zip(*pairs))
    o = np.lexsort((obs_img[b], obs_img[a]))
    return a[o], b[o]


def test_track_pairs_in_chunks_equal_all_pairs():
    rng = np.random.default_rng(0)
    n_pt, n_img = 40, 9
    obs_pt = rng.integers(0, n_pt + 1, 300)  # n_pt: an observation of no point
    obs_img = rng.integers(0, n_img, 300)  # repeated images within a track too
    want_a, want_b = _all_pairs(obs_pt, n_pt, obs_img)
    for chunk in (1, 7, 1 << 22):
        a, b, ip, ip_a, ip_b = track_pairs(obs_pt, n_pt, obs_img, chunk_pairs=chunk)
        np.testing.assert_array_equal(a, want_a)
        np.testing.assert_array_equal(b, want_b)
        np.testing.assert_array_equal(ip_a[ip], obs_img[a])
        np.testing.assert_array_equal(ip_b[ip], obs_img[b])
        assert np.all(np.diff(ip) >= 0) and len(ip_a) == len(np.unique(ip_a * n_img + ip_b))


def test_chunked_residual_equals_whole_array_residual(gcp_block, monkeypatch):
    _, start = gcp_block
    opts = ba.SolveOptions(linear_solver="dense_cholesky", covariance=False, loss="huber")
    plan = analyze(start, ba.Refine(), ba.Gauge.controlled(), opts)
    data = problem_data(plan, start)
    st = plan.structure
    y = initial_unknowns(st, data)
    want = normal.residual_fn(st, y, data)
    monkeypatch.setattr(normal, "CHUNKED_MIN_OBS", 0)
    monkeypatch.setattr(normal, "OBS_CHUNK", 97)
    got = jax.jit(lambda y, d: normal.residual_fn(st, y, d))(y, data)
    assert len(got) == len(want)
    for a, b in zip(got, want):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0,
                                   atol=1e-12 * max(float(np.abs(b).max()), 1.0))
