"""Datum definitions: free-network gauges (first pose + scale, inner constraints) and
camera-position priors as the controlled datum."""

import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba.gauge import projection_centres
from tests.ba.synth import make_block


def _centres(p):
    return projection_centres(p.quat_wxyz, p.translation)


@pytest.fixture(scope="module")
def free_block():
    # the golden free block's shape (tests/reference/make_ba_golden.py): the first-pose solve
    # shares its compile with test_golden.py's outlier_rejection case
    truth, start = make_block(seed=2, n_img=8, n_pt=60, noise_px=0.5)
    return truth, start


@pytest.fixture(scope="module")
def target_block():
    """90 points: enough that the known target pins k1, k2 below their prior sigma."""
    return make_block(seed=2, n_img=8, n_pt=90, noise_px=0.5)


def test_inner_and_first_pose_gauges_give_the_same_gauge_invariant_solution(free_block):
    truth, start = free_block
    fp = ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.first_pose_and_scale(0, 1))
    inner = ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.inner())
    assert np.isclose(fp.summary.final_cost, inner.summary.final_cost, rtol=1e-7)
    sig = np.asarray(fp.intrinsics_report[0]["sigma"])
    diff = fp.problem.intrinsics[0] - inner.problem.intrinsics[0]
    assert np.all(np.abs(diff) < 0.02 * sig)
    np.testing.assert_allclose(inner.intrinsics_report[0]["sigma"], sig, rtol=1e-3)
    # first pose held exactly, scale held by one translation component of image 1
    assert np.array_equal(fp.problem.quat_wxyz[0], start.quat_wxyz[0])
    assert np.array_equal(fp.problem.translation[0], start.translation[0])
    assert np.sum(fp.problem.translation[1] == start.translation[1]) == 1
    # inner: the adjusted points + centres have no similarity offset from the start
    A = np.concatenate([inner.problem.points, _centres(inner.problem)])
    B = np.concatenate([start.points, _centres(start)])
    np.testing.assert_allclose(A.mean(0), B.mean(0), atol=1e-6)
    A0, B0 = A - A.mean(0), B - B.mean(0)
    assert abs(np.sum(A0 * A0) / np.sum(A0 * B0) - 1) < 1e-6  # scale
    M = B0.T @ A0
    np.testing.assert_allclose(M - M.T, 0, atol=1e-6 * np.abs(M).max())  # no rotation offset
    # reprojection is invariant under the similarity
    assert abs(inner.summary.rms_px - fp.summary.rms_px) < 1e-6
    # no gauge at all (LM damping only, as Ceres on BAL): same minimum, same sigma0/sigmas
    free = ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.free())
    assert np.isclose(free.summary.final_cost, fp.summary.final_cost, rtol=1e-7)
    assert np.isclose(free.summary.sigma0, fp.summary.sigma0, rtol=1e-6)
    np.testing.assert_allclose(free.intrinsics_report[0]["sigma"], sig, rtol=1e-3)


def test_camera_position_priors_define_the_datum(free_block):
    truth, start = free_block
    rng = np.random.default_rng(4)
    C = _centres(truth)
    priors = start.replace(position_prior_xyz=C + 0.02 * rng.standard_normal(C.shape),
                           position_prior_sigma=np.full(C.shape, 0.02))
    res = ba.solve(priors, refine=ba.Refine(), gauge=ba.Gauge.controlled(),
                   options=ba.SolveOptions(covariance=False))
    err = _centres(res.problem) - C
    assert np.sqrt(np.mean(err ** 2)) < 0.03
    # the prior terms are part of the reported Ceres cost
    assert res.summary.final_cost > 0
    # two collinear priors leave rotation about their line and more free
    few = start.replace(position_prior_xyz=C, position_prior_sigma=np.where(
        np.arange(len(C))[:, None] < 2, 0.02, np.inf) * np.ones(C.shape))
    with pytest.raises(ValueError, match="datum is undefined"):
        ba.solve(few, refine=ba.Refine(), gauge=ba.Gauge.controlled())


def test_known_points_and_an_intrinsic_prior_calibrate_the_camera(target_block):
    truth, start = target_block
    cov = np.diag([4.0, 4.0, 4.0, 1e-4, 1e-4])
    cal = start.replace(points=truth.points.copy(), intrinsic_prior_mean=truth.intrinsics.copy(),
                        intrinsic_prior_cov=cov[None])
    res = ba.solve(cal, refine=ba.Refine(points=False), gauge=ba.Gauge.controlled())
    p = res.problem
    assert p.points.tobytes() == cal.points.tobytes()  # the target defines the datum
    grp = res.intrinsics_report[0]
    assert np.all(np.asarray(grp["sigma"]) < np.sqrt(np.diag(cov)))
    assert np.all(np.abs(p.intrinsics[0] - truth.intrinsics[0]) < 3 * np.asarray(grp["sigma"]))
    # the cost is reprojection + the prior's Mahalanobis term, computed independently
    from jaxcal.ba.result import project_all as _project_all
    uv, _ = _project_all(p)
    e = (uv - p.obs_pixels) / p.obs_sigma_px[:, None]
    d = p.intrinsics[0] - truth.intrinsics[0]
    want = 0.5 * np.sum(e * e) + 0.5 * d @ np.linalg.solve(cov, d)
    assert np.isclose(res.summary.final_cost, want, rtol=1e-10)


def test_similarity_rank_keeps_the_null_space_with_few_constraints():
    """Two points (6 rows < 7 generators): rank 6, the free DOF is the rotation about their
    line; 2000 points: rank 7 (the SVD computes no 6000 x 6000 U)."""
    from jaxcal.ba.gauge import describe_null, similarity_rank

    rank, null = similarity_rank([np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])], np.zeros((0, 3)))
    assert rank == 6 and null.shape == (7, 1)
    assert "rot" in describe_null(null)
    rank, null = similarity_rank([np.random.default_rng(0).normal(size=(2000, 3))], np.zeros((0, 3)))
    assert rank == 7 and null.shape == (7, 0)
