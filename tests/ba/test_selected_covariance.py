"""The selected inverse (S^-1 on the sparse factor's pattern) against numpy's dense inverse,
and a solve's covariance by it against the dense covariance of the same solution: pose,
point and intrinsic sigmas to 1e-8 relative."""

from __future__ import annotations

import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba import ordering, sparse
from jaxcal.ba.selected_inverse import SelectedCovariance, selected_covariance, selected_inverse
from tests.ba.synth import random_block_spd, shuffled_collection


def _block_spd(sizes, density, seed):
    """(A (n, n), lower-triangle rows, cols) of `synth.random_block_spd`."""
    A, _ = random_block_spd(seed, sizes, density)
    r, c = np.nonzero(np.tril(A))
    return A, r, c


@pytest.mark.parametrize("relax", [None, (0, 0, 0)])
@pytest.mark.parametrize("sizes", [[9] * 40 + [18] * 5, [5] * 20 + [7] * 20])
def test_selected_inverse_equals_the_dense_inverse(sizes, relax, monkeypatch):
    """On the pattern (every entry of A) and off it (column solves), with amalgamated and
    fundamental supernodes; a held column reads 0."""
    if relax is not None:
        monkeypatch.setattr(ordering, "NRELAX", relax)
    A, r, c = _block_spd(sizes, 0.05, len(sizes))
    n = A.shape[0]
    an = sparse.SymbolicCholesky(n, r, c)
    zbuf, Ls = selected_inverse(an, A[r, c])
    Z = np.linalg.inv(A)
    C = SelectedCovariance(an, zbuf, Ls, np.ones(n))
    scale = np.abs(Z).max()
    assert np.all(an.slots(r, c) >= 0)  # S's pattern is inside the factor's
    np.testing.assert_allclose(C[r, c], Z[r, c], rtol=0, atol=1e-12 * scale)
    assert not C._columns  # read from the selected inverse alone
    i = np.arange(n)
    outside = an.slots(i[:, None], i[None, :]) < 0
    assert outside.any()  # the test reaches the column solves
    np.testing.assert_allclose(C[i[:, None], i[None, :]], Z, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(C.diagonal(), np.diag(Z), rtol=1e-12)
    mask = np.ones(n)
    mask[3] = 0.0
    Cm = SelectedCovariance(an, zbuf, Ls, mask)
    assert np.all(Cm[np.full(n, 3), i] == 0.0) and Cm[i[:1], np.array([n])][0] == 0.0


def test_selected_covariance_of_an_indefinite_matrix_is_none():
    rows, cols = np.array([0, 1, 1]), np.array([0, 1, 0])
    assert selected_covariance(2, rows, cols, np.array([1.0, 1.0, 2.0]), np.ones(2)) is None
    assert selected_covariance(2, rows, cols, np.array([1.0, np.nan, 0.0]), np.ones(2)) is None


@pytest.fixture(scope="module")
def solved():
    """The shuffled 30-image collection, solved once per covariance inverse (the same
    solution: the inverse does not touch the solve)."""
    prob = shuffled_collection()
    out = {}
    for how in ("dense", "selected"):
        out[how] = ba.solve(prob, refine=ba.Refine(), gauge=ba.Gauge.first_pose_and_scale(),
                            options=ba.SolveOptions(max_steps=15, covariance_inverse=how),
                            throw=False)
    return out


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    return float(np.nanmax(np.abs(a - b)) / np.nanmax(np.abs(b)))


def test_solve_with_the_selected_inverse_gives_the_dense_sigmas(solved):
    d, s = solved["dense"], solved["selected"]
    C = s.covariance.camera_cov_unscaled
    assert isinstance(C, SelectedCovariance) and isinstance(d.covariance.camera_cov_unscaled,
                                                            np.ndarray)
    assert s.summary.final_cost == d.summary.final_cost
    assert s.summary.sigma0 == pytest.approx(d.summary.sigma0, rel=1e-12)
    solved_columns = set(C._columns)  # (the intrinsics of groups that share no point)
    for a, b in zip(s.pose_sigmas(), d.pose_sigmas()):
        assert _rel(a, b) < 1e-8
    assert _rel(s.point_sigmas(), d.point_sigmas()) < 1e-8
    assert set(C._columns) == solved_columns  # poses and points read the pattern alone
    assert _rel(s.point_covariance([0, 7, 99]), d.point_covariance([0, 7, 99])) < 1e-8
    for gs, gd in zip(s.intrinsics_report, d.intrinsics_report):
        assert _rel(gs.sigma, gd.sigma) < 1e-8
    assert _rel(s.camera_covariance()["cov"], d.camera_covariance()["cov"]) < 1e-8
    n = C.n
    assert len(C.zbuf) < 0.7 * n * n  # a sparse factor: not the whole inverse
