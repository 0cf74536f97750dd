"""The rotation-axis adjustment on rendered sessions with truth (jaxcal.turntable.simulate):
exact on noise-free corners, truth within 3 posterior sigma, better than the circle + PCA
baseline on the same corners (axis-to-optical-axis angle and held-out board poses), with and
without encoder angles. Every solve here has the same shapes (8 positions x 63 corners,
OPENCV): one compile serves the file."""

import numpy as np
import pytest

from jaxcal.turntable.adjust import calibrate_axis, line_angle_deg
from jaxcal.turntable.experiment import CALIB_IDX, run_trial, summarize
from jaxcal.turntable.simulate import simulate_session


def _mahalanobis2(err, cov):
    """err^T pinv(cov) err on the rank-2 covariance of a direction or axis point."""
    return float(err @ np.linalg.pinv(cov, rcond=1e-9, hermitian=True) @ err)


@pytest.fixture(scope="module")
def session():
    return simulate_session(0, noise_px=0.15)


def test_noise_free_corners_give_the_true_axis_exactly():
    s = simulate_session(4, noise_px=0.0)
    r = calibrate_axis(s.corner_views(CALIB_IDX), s.calibration(), s.angle_deg[CALIB_IDX])
    assert line_angle_deg(r.direction, s.direction) < 1e-7 and r.direction @ s.direction > 0
    np.testing.assert_allclose(r.point_m, s.point_m, atol=1e-9)
    np.testing.assert_allclose(r.angle_deg, s.angle_deg[CALIB_IDX], atol=1e-7)
    assert r.rms_px < 1e-6


@pytest.mark.parametrize("use_angles", [True, False], ids=["encoder", "unknown_angles"])
def test_truth_lies_within_three_posterior_sigma(session, use_angles):
    s = session
    ang = s.angle_deg[CALIB_IDX] if use_angles else None
    r = calibrate_axis(s.corner_views(CALIB_IDX), s.calibration(), ang)
    assert r.summary.success
    # chi-square with 2 DOF: 11.8 is its 99.73 % point ("3 sigma")
    assert _mahalanobis2(r.direction - s.direction, r.cov_direction) < 11.8
    assert _mahalanobis2(r.point_m - s.point_m, r.cov_point) < 11.8
    d_ang = (r.angle_deg - s.angle_deg[CALIB_IDX] + 180) % 360 - 180
    assert np.all(np.abs(d_ang[1:]) < 3 * r.sigma_angle_deg[1:])
    # sigma0 estimates the rendered noise (0.15 px) over the a-priori 0.2 px
    assert abs(r.sigma0 - 0.75) < 0.08
    assert abs(r.rms_px - 0.15 * np.sqrt(2)) < 0.02  # per corner (2-D), as cv2.calibrateCamera
    assert 0.002 < r.sigma_direction_deg < 0.05
    if use_angles:  # the encoder prior tightens the angles
        assert np.all(r.sigma_angle_deg[1:] < 0.01)


def test_adjustment_beats_the_circle_fit_on_the_same_corners():
    trials = [run_trial(seed) for seed in range(8)]
    summ = summarize(trials)
    adj, base = summ["adjusted"], summ["baseline"]
    for key in ("optical_axis_angle_error_deg", "direction_error_deg",
                "heldout_rotation_rms_deg", "heldout_rms_px"):
        assert adj[key]["rms"] < base[key]["rms"], (key, adj[key], base[key])
    # held-out corners predicted from the adjusted axis: every trial, near the noise (0.15 px
    # per coordinate: 0.21 px per corner)
    assert all(t["adjusted"]["heldout_rms_px"] < t["baseline"]["heldout_rms_px"] for t in trials)
    assert adj["heldout_rms_px"]["max"] < 0.23


def test_angles_must_match_the_positions(session):
    with pytest.raises(ValueError, match="8 finite angles"):
        calibrate_axis(session.corner_views(CALIB_IDX), session.calibration(), [0.0, 45.0])


@pytest.mark.slow
def test_monte_carlo_error_is_below_the_papers_and_the_baselines():
    """30 trials at 0.15 px: the RMS axis-to-optical-axis angle error of the adjustment is
    below Niu et al.'s 0.027 deg and below the baseline's on the same corners; the posterior
    direction sigma matches the Monte Carlo RMS direction error within 25 %."""
    trials = [run_trial(seed) for seed in range(100, 130)]
    summ = summarize(trials)
    adj, base = summ["adjusted"], summ["baseline"]
    assert adj["optical_axis_angle_error_deg"]["rms"] < 0.027
    assert adj["optical_axis_angle_error_deg"]["rms"] < base["optical_axis_angle_error_deg"]["rms"]
    assert adj["direction_error_deg"]["rms"] < base["direction_error_deg"]["rms"]
    ratio = summ["mean_sigma_direction_deg"] / adj["direction_error_deg"]["rms"]
    assert 0.75 < ratio < 1.25, ratio


def test_refined_intrinsics_move_to_the_truth_within_three_sigma(session):
    """--refine-intrinsics: a calibration with its focal 0.5 % off (and sigmas) is pulled back
    by the session's corners; the held focal of the plain run stays bitwise at the file's."""
    from jaxcal.io.calibration import calibration_dict_from_params

    s = session
    p = s.params.copy()
    p[:2] *= 1.005
    sig = np.where(np.arange(len(p)) < 4, 1.0, 0.0)  # fx, fy, cx, cy free; distortion held
    cal = calibration_dict_from_params(s.model, s.width, s.height, p, pixel_origin="opencv",
                                       sigma=np.where(sig > 0, sig, np.nan))
    views = s.corner_views(CALIB_IDX)
    r = calibrate_axis(views, cal, s.angle_deg[CALIB_IDX], refine_intrinsics=True)
    assert set(r.intrinsics_sigma) == {"fx", "fy", "cx", "cy"}
    for j, n in enumerate(("fx", "fy", "cx", "cy")):
        assert abs(r.intrinsics[n] - s.params[j]) < 3 * r.intrinsics_sigma[n], n
    held = calibrate_axis(views, cal, s.angle_deg[CALIB_IDX])
    assert held.intrinsics["fx"] == p[0] and held.intrinsics_sigma == {}
