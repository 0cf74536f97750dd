"""Simulated target sessions with known truth: jaxcal recovers the camera within its own
posterior sigmas; fixed parameters, outlier rejection, errors and warnings."""

import numpy as np
import pytest

from jaxcal.calib import Board, calibrate_views
from jaxcal.calib.synthetic import simulate_session

TRUE = np.array([540.0, 538.0, 330.0, 242.0, -0.28, 0.07, 0.0015, -0.0005])  # OPENCV


@pytest.fixture(scope="module")
def session():
    # 13 views x 54 corners: the shapes of the OpenCV samples, so the compiled solve is reused.
    return simulate_session("OPENCV", TRUE, 640, 480, Board(), num_views=13, noise_px=0.3, seed=7)


@pytest.fixture(scope="module")
def result_ba(session):
    return calibrate_views(session, 640, 480, model="OPENCV", engine="ba", board=Board())


def test_parameters_are_recovered_within_three_posterior_sigma(result_ba):
    z = (result_ba.params - TRUE) / result_ba.sigma
    assert np.all(np.abs(z) < 3), dict(zip(result_ba.param_names, z.round(2)))


def test_sigma0_estimates_the_simulated_noise(result_ba):
    assert abs(result_ba.sigma0 / 0.3 - 1) < 0.1


def test_poses_are_recovered(result_ba, session):
    for v, s in zip(result_ba.views, session):
        # ~1 px principal-point uncertainty at f = 540 px is ~0.1 deg of attitude
        assert np.linalg.norm(v.translation - s.translation) < 0.01 * np.linalg.norm(s.translation)
        angle = np.arccos(np.clip((np.trace(v.rotation.T @ s.rotation) - 1) / 2, -1, 1))
        assert np.degrees(angle) < 0.5


def test_dense_engine_agrees_with_the_bundle_adjuster(result_ba, session):
    dense = calibrate_views(session, 640, 480, model="OPENCV", engine="dense", board=Board())
    np.testing.assert_allclose(dense.params, result_ba.params, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(dense.sigma, result_ba.sigma, rtol=1e-3)


def test_fixed_parameters_stay_exactly_at_zero_and_get_zero_sigma(session):
    res = calibrate_views(session, 640, 480, model="OPENCV", fix=("p1", "p2"), engine="dense")
    for name in ("p1", "p2"):
        j = res.param_names.index(name)
        assert res.params[j] == 0.0 and res.sigma[j] == 0.0
        assert np.all(res.covariance[j] == 0)
    assert "p1" in res.fixed


def test_a_noisy_view_is_flagged_and_rejected_on_request(session):
    bad = [s for s in simulate_session("OPENCV", TRUE, 640, 480, num_views=8, noise_px=0.2, seed=3)]
    bad[2].pixels = bad[2].pixels_true + np.random.default_rng(0).normal(0, 2.0, bad[2].pixels.shape)
    res = calibrate_views(bad, 640, 480, model="OPENCV", engine="dense", reject_outliers=True)
    flags = {p["image"]: (p["outlier"], p["used"]) for p in res.per_image}
    assert flags["sim002"] == (True, False)
    assert sum(p["used"] for p in res.per_image) == 7
    assert res.rms_px < 0.35


def test_fewer_than_three_views_is_a_clear_error(session):
    with pytest.raises(ValueError, match="at least 3 views.*inner-corners"):
        calibrate_views(session[:2], 640, 480, model="OPENCV", engine="dense", board=Board())


def test_unknown_fixed_parameter_names_the_model_parameters(session):
    with pytest.raises(ValueError, match="has no parameter 'k3'"):
        calibrate_views(session, 640, 480, model="OPENCV", fix=("k3",), engine="dense")


def test_fronto_parallel_boards_and_empty_frame_regions_are_warned_about():
    views = simulate_session("OPENCV", TRUE, 640, 480, num_views=6, noise_px=0.2, seed=1,
                             max_tilt_deg=4.0, spread=0.05, fill=(0.3, 0.35))
    res = calibrate_views(views, 640, 480, model="OPENCV", engine="dense", fix=("k2", "p1", "p2"))
    text = " ".join(res.warnings)
    assert "fronto-parallel" in text
    assert "no corners in frame region" in text and "top-left" in text


def test_scale_to_resolution_matches_projection_at_the_new_resolution():
    from jaxcal.calib import scale_to_resolution
    from jaxcal.calib._refine import project_views

    pts = np.array([[0.1, -0.05, 1.0], [-0.3, 0.2, 1.5], [0.0, 0.0, 2.0]])
    eye = np.eye(3)[None]
    uv, _ = project_views("OPENCV", TRUE, eye, np.zeros((1, 3)), pts, np.zeros(3, np.int64))
    half = scale_to_resolution("OPENCV", TRUE, (640, 480), (320, 240))
    uv2, _ = project_views("OPENCV", half, eye, np.zeros((1, 3)), pts, np.zeros(3, np.int64))
    # pixel corners scale: (u + 0.5) s - 0.5 in OpenCV's pixel-centre convention
    np.testing.assert_allclose(uv2, (uv + 0.5) * 0.5 - 0.5, atol=1e-9)


def test_implausible_k1_and_off_centre_principal_point_are_warned_about(result_ba):
    import dataclasses

    from jaxcal.calib.calibrate import diagnose

    p = result_ba.params.copy()
    p[result_ba.param_names.index("k1")] = -1.4
    p[result_ba.param_names.index("cx")] = 430.0
    text = " ".join(diagnose(dataclasses.replace(result_ba, params=p)))
    assert "|k1| = 1.4 > 1" in text
    assert "principal point (430.0" in text
    assert not any("k1" in w or "principal point" in w for w in result_ba.warnings)


def test_partial_charuco_views_calibrate_to_the_truth():
    board = Board("charuco", 4, 6, 0.04, 0.02, "DICT_6X6_250")
    truth = TRUE * np.array([1, 1, 1, 1, 1, 1, 0, 0])  # no decentering: p1, p2 held at 0 below
    views = simulate_session("OPENCV", truth, 640, 480, board, num_views=10, noise_px=0.2, seed=4,
                             fill=(0.3, 0.5))
    rng = np.random.default_rng(0)
    for v in views:  # each view keeps a random subset of its corners, as occluded ChArUco boards do
        keep = np.sort(rng.choice(24, size=rng.integers(10, 25), replace=False))
        v.pixels, v.point_ids, v.object_points = v.pixels[keep], v.point_ids[keep], None
    res = calibrate_views(views, 640, 480, model="OPENCV", engine="dense", board=board,
                          fix=("p1", "p2"))
    assert [p["num_points"] for p in res.per_image] == [len(v.point_ids) for v in views]
    free = res.sigma > 0
    assert free.sum() == 6
    z = (res.params[free] - truth[free]) / res.sigma[free]
    assert np.all(np.abs(z) < 3), z


@pytest.mark.slow
def test_posterior_sigmas_match_the_monte_carlo_spread():
    # 24 independent noise draws on one fixed geometry: the empirical standard deviation of
    # each parameter should match the mean posterior sigma (chi distribution: +-30 % at n = 24).
    base = simulate_session("OPENCV", TRUE, 640, 480, num_views=10, noise_px=0.3, seed=21)
    rng = np.random.default_rng(5)
    est, sig = [], []
    for _ in range(24):
        for v in base:
            v.pixels = v.pixels_true + rng.normal(0, 0.3, v.pixels_true.shape)
        r = calibrate_views(base, 640, 480, model="OPENCV", engine="dense")
        est.append(r.params)
        sig.append(r.sigma)
    ratio = np.std(est, axis=0, ddof=1) / np.mean(sig, axis=0)
    print("MC std / posterior sigma:", dict(zip(r.param_names, ratio.round(2))))
    assert np.all((ratio > 0.65) & (ratio < 1.4)), ratio.round(2)
