"""`solver_cost`: the estimates' closed forms, auto as their argmin, and the choices the
structures of a small block, a sequence and a 2-D grid call for (plan inputs built with
numpy; nothing solved or compiled)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.ba import solver_cost as C
from jaxcal.ba.plan import band_ordering
from jaxcal.ba.sparse import SymbolicCholesky

M = 9  # BAL image: 6 pose + 3 intrinsic columns of its own group


def lattice(nx, ny, rx, ry, points_per_image=50):
    """Plan inputs of nx x ny images whose neighbours within (rx, ry) lattice steps share
    points: dict of choose()'s keyword arguments (band from plan.band_ordering)."""
    n = nx * ny
    ix, iy = np.divmod(np.arange(n), ny)
    near = (np.abs(ix[:, None] - ix[None, :]) <= rx) & (np.abs(iy[:, None] - iy[None, :]) <= ry)
    a, b = np.nonzero(near)
    keep = a < b
    img_cols = M * np.arange(n)[:, None] + np.arange(M)
    n_c = M * n
    band, _ = band_ordering(n_c, img_cols, a[keep], b[keep])
    n_obs = n * points_per_image
    return dict(n_c=n_c, img_cols=img_cols, ip_a=a[keep], ip_b=b[keep], n_obs=n_obs,
                n_pairs=int(keep.sum()) * points_per_image // 4, band=band)


def test_dense_estimate_is_its_flops_over_the_measured_rate_plus_its_assembly():
    s = lattice(6, 1, 2, 0)
    est = C.estimates(**{**s, "n_pairs": 0})  # no assembly term
    n = 6 * M
    assert est["dense_cholesky"] == pytest.approx(
        n ** 3 / 3 / C.DENSE_FLOPS_PER_S + n ** 2 * C.DENSE_S_PER_ENTRY, rel=1e-12)


def test_banded_estimate_is_its_closed_form():
    n_c, bs = 1000, 64
    nb = -(-n_c // bs)
    expected = C.BANDED_S_PER_CALL + nb * (7 / 3 * bs ** 3 / C.BANDED_FLOPS_PER_S
                                           + C.BANDED_S_PER_BLOCK)
    assert C.banded_seconds(n_c, bs) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("shape", [(6, 1, 2, 0), (300, 1, 5, 0), (20, 20, 2, 1), (10, 30, 3, 1)])
def test_auto_returns_the_argmin_of_the_estimates(shape):
    name, est = C.choose("auto", **lattice(*shape))
    assert est[name] == min(est.values())


def test_a_small_block_picks_dense():
    name, est = C.choose("auto", **lattice(6, 1, 2, 0))
    assert name == "dense_cholesky"
    assert set(est) >= {"dense_cholesky", "pcg"}


def test_a_sequence_has_a_banded_estimate_below_dense():
    s = lattice(300, 1, 5, 0)
    assert s["band"] > 0  # band_ordering finds the sequence's narrow band
    est = C.estimates(**s)
    assert est["banded_cholesky"] < est["dense_cholesky"]


def test_a_2d_grid_has_sparse_below_banded():
    s = lattice(20, 20, 2, 1)
    bs, _ = band_ordering(s["n_c"], s["img_cols"], s["ip_a"], s["ip_b"], always=True)
    est = C.estimates(**{**s, "band": bs})
    assert est["sparse_cholesky"] < est["banded_cholesky"] < est["dense_cholesky"]
    assert C.choose("auto", **{**s, "band": bs})[0] != "banded_cholesky"


def test_an_explicit_request_is_honoured_and_still_estimated():
    s = lattice(20, 20, 2, 1)
    name, est = C.choose("dense_cholesky", **s)
    assert name == "dense_cholesky" and "dense_cholesky" in est and "pcg" in est
    name, est = C.choose("sparse_cholesky", **lattice(6, 1, 2, 0))
    assert name == "sparse_cholesky" and "sparse_cholesky" in est
    with pytest.raises(ValueError, match="choose"):
        C.choose("cholesky", **s)


def test_rigs_and_extra_terms_leave_out_the_paths_plan_refuses():
    s = lattice(300, 1, 5, 0)
    assert "banded_cholesky" not in C.estimates(**s, extra_terms=True)
    est = C.estimates(**s, rig=True)
    assert "banded_cholesky" not in est and "pcg" not in est


@pytest.mark.parametrize("shape", [(40, 1, 6, 0), (12, 12, 2, 1), (10, 20, 3, 2)])
def test_supernodal_counts_match_the_symbolic_analysis(shape):
    """The node-graph count against sparse.SymbolicCholesky on the scalar pattern (the same
    ordering and amalgamation; supervariables may merge differently, so not bitwise)."""
    s = lattice(*shape)
    n_c, ic, a, b = s["n_c"], s["img_cols"], s["ip_a"], s["ip_b"]
    ti, tj = np.tril_indices(M)
    rows = np.concatenate([ic[:, ti].ravel(), ic[a][:, :, None].repeat(M, 2).ravel(), np.arange(n_c)])
    cols = np.concatenate([ic[:, tj].ravel(), ic[b][:, None, :].repeat(M, 1).ravel(), np.arange(n_c)])
    an = SymbolicCholesky(n_c, rows, cols)
    flops, fronts, nnz = C.supernodal_counts(n_c, ic, a, b)
    assert flops == pytest.approx(an.flops, rel=0.25)
    assert nnz == pytest.approx(an.nnz_factor, rel=0.25)
    assert fronts == pytest.approx(an.num_supernodes, rel=0.5, abs=2)


def test_analyze_records_the_estimates_and_auto_takes_their_argmin():
    import jaxcal.ba as ba
    from benchmarks.bal import ARRAY_KEYS
    from benchmarks.synthetic_bal import make_synthetic_bal
    from jaxcal.ba.plan import analyze
    from jaxcal.io.bal import problem_from_bal_arrays

    arrays = make_synthetic_bal(30, 600, 1800, seed=3)
    problem = problem_from_bal_arrays(*(arrays[k] for k in ARRAY_KEYS))
    plan = analyze(problem, ba.Refine(), ba.Gauge.free(), ba.SolveOptions(covariance=False))
    est, st = plan.linear_solver_estimates, plan.structure
    assert est[st.linear_solver] == min(est.values())
    assert (st.band > 0) == (st.linear_solver == "banded_cholesky")
    forced = analyze(problem, ba.Refine(), ba.Gauge.free(),
                     ba.SolveOptions(linear_solver="pcg", covariance=True))
    assert forced.structure.linear_solver == "pcg" and "pcg" in forced.linear_solver_estimates


def test_graph_diameter_is_exact_on_a_path_and_a_grid():
    """The double breadth-first sweep against the closed forms: n - 1 hops on a path of n
    images, (a - 1) + (b - 1) on an a x b grid joined to its 4 neighbours; PCG's expected
    iterations follow it, floored and capped."""
    from jaxcal.ba.solver_cost import PCG_MIN_ITERATIONS, graph_diameter, pcg_iterations

    n = 40
    a = np.arange(n - 1)
    assert graph_diameter(n, a, a + 1) == n - 1
    r, c = 7, 11
    idx = np.arange(r * c).reshape(r, c)
    ia = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    ib = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    assert graph_diameter(r * c, ib, ia) == (r - 1) + (c - 1)
    assert pcg_iterations(2, np.array([0]), np.array([1]), 500) == PCG_MIN_ITERATIONS
    assert pcg_iterations(n, a, a + 1, 100) == 100  # the cap
