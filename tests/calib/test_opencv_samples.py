"""jaxcal's calibration of OpenCV's 13 sample images against cv2.calibrateCamera on the SAME
detections (findChessboardCorners + cornerSubPix 11x11) and the same model (OPENCV = k1, k2,
p1, p2; cv2 with CALIB_FIX_K3)."""

import numpy as np
import pytest

pytestmark = pytest.mark.opencv


def test_all_thirteen_sample_boards_are_detected(sample_detections):
    assert [d.found for d in sample_detections] == [True] * 13
    assert all(d.num_points == 54 for d in sample_detections)


def test_focal_lengths_agree_with_cv2_within_a_tenth_of_a_percent(sample_result, cv2_reference):
    K = cv2_reference["K"]
    fx, fy, cx, cy = sample_result.pinhole()
    assert abs(fx / K[0, 0] - 1) < 1e-3
    assert abs(fy / K[1, 1] - 1) < 1e-3


def test_principal_point_agrees_with_cv2_within_half_a_pixel(sample_result, cv2_reference):
    K = cv2_reference["K"]
    _, _, cx, cy = sample_result.pinhole()
    assert abs(cx - K[0, 2]) < 0.5
    assert abs(cy - K[1, 2]) < 0.5


def test_distortion_agrees_with_cv2_within_one_posterior_sigma(sample_result, cv2_reference):
    d = cv2_reference["dist"]
    for i, name in enumerate(("k1", "k2", "p1", "p2")):
        j = sample_result.param_names.index(name)
        assert abs(sample_result.params[j] - d[i]) < sample_result.sigma[j], name
    assert d[4] == 0.0  # k3 held, as the OPENCV model has none


def test_rms_equals_cv2_rms_within_one_percent_in_cv2_convention(sample_result, cv2_reference):
    # Both are sqrt(sum |r|^2 / n_points) over 2-D points.
    assert abs(sample_result.rms_px / cv2_reference["rms"] - 1) < 0.01
    per_view = np.array([v.rms_px for v in sample_result.views])
    np.testing.assert_allclose(per_view, cv2_reference["per_view"], rtol=0.01)


def test_posterior_sigmas_agree_with_cv2_std_deviations_within_ten_percent(sample_result, cv2_reference):
    # cv2: sigma0^2 = sum r^2 / (2 n_points - n_free), n_free = 8 intrinsics + 6 per view.
    sd = cv2_reference["sd"]
    cv_order = {"fx": 0, "fy": 1, "cx": 2, "cy": 3, "k1": 4, "k2": 5, "p1": 6, "p2": 7}
    for name, i in cv_order.items():
        j = sample_result.param_names.index(name)
        assert abs(sample_result.sigma[j] / sd[i] - 1) < 0.10, name
    n = 13 * 54
    sigma0_cv = np.sqrt((cv2_reference["rms"] ** 2 * n) / (2 * n - 8 - 6 * 13))
    assert abs(sample_result.sigma0 / sigma0_cv - 1) < 0.01


def test_refined_poses_reproject_like_cv2_poses(sample_result, cv2_reference):
    import cv2

    for v, rvec, tvec in zip(sample_result.views, cv2_reference["rvecs"], cv2_reference["tvecs"]):
        R, _ = cv2.Rodrigues(rvec)
        assert np.degrees(np.arccos(np.clip((np.trace(R.T @ v.rotation) - 1) / 2, -1, 1))) < 0.05
        assert np.linalg.norm(v.translation - tvec.ravel()) < 1e-3 * np.linalg.norm(tvec)


def test_outlier_views_are_those_above_twice_the_median(sample_result):
    rms = np.array([v.rms_px for v in sample_result.views])
    flagged = {v.image for v in sample_result.views if v.outlier}
    assert flagged == {v.image for v, r in zip(sample_result.views, rms) if r > 2 * np.median(rms)}
    assert "left02.jpg" in flagged  # the file OpenCV ships lists left02 as the worst view


def test_holdout_test_rms_exceeds_train_rms_without_overfitting(sample_result):
    h = sample_result.validation["holdout"]
    assert h["k"] == 3 and len(h["folds"]) == 3
    assert sum(len(f["test_images"]) for f in h["folds"]) == 13
    assert h["test_rms_px"] > h["train_rms_px"]
    assert not h["overfitting"]


def test_undistortion_straightens_the_board_lines(sample_result):
    s = sample_result.validation["straightness"]
    assert s["undistorted_rms_px"] < 0.3 * s["raw_rms_px"]
    assert s["undistorted_rms_px"] < 0.3


def test_undistorted_corners_agree_with_cv2_undistort_points(sample_result, cv2_reference):
    import cv2

    from jaxcal.calib.calibrate import undistort_pixels

    v = sample_result.views[0]
    fx, fy, cx, cy = sample_result.pinhole()
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    p = dict(zip(sample_result.param_names, sample_result.params))
    dist = np.array([p["k1"], p["k2"], p["p1"], p["p2"]])
    ref = cv2.undistortPoints(v.pixels.reshape(-1, 1, 2), K, dist, P=K,
                              criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    np.testing.assert_allclose(undistort_pixels("OPENCV", sample_result.params, v.pixels),
                               ref.reshape(-1, 2), atol=1e-6)
