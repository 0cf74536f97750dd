"""Fisheye (OPENCV_FISHEYE = Kannala-Brandt) calibration against cv2.fisheye.calibrate on the
same detections: a simulated 180-degree-FOV camera with known truth, and 8 real fisheye views."""

from pathlib import Path

import numpy as np
import pytest

from jaxcal.calib import Board, calibrate_views, detect_images
from jaxcal.calib.synthetic import simulate_session

pytestmark = pytest.mark.opencv

# 800x800 px, f = 255 px: theta = 90 deg maps to r ~ 400 px, i.e. a 180-degree field of view.
TRUE = np.array([255.0, 254.0, 401.0, 398.0, 0.03, -0.01, 0.002, -0.0003])
FISHEYE_DATA = Path(__file__).resolve().parents[1] / "data" / "fisheye"


def _cv2_fisheye(obj, img, size):
    import cv2

    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    rms, K, D, _, _ = cv2.fisheye.calibrate([o.reshape(-1, 1, 3) for o in obj],
                                            [p.reshape(-1, 1, 2) for p in img], size, None, None,
                                            flags=flags, criteria=crit)
    return rms, K, D.ravel()


def _compare(res, rms, K, D):
    fx, fy, cx, cy = res.pinhole()
    assert abs(fx / K[0, 0] - 1) < 1e-3 and abs(fy / K[1, 1] - 1) < 1e-3
    assert abs(cx - K[0, 2]) < 0.5 and abs(cy - K[1, 2]) < 0.5
    for i, name in enumerate(("k1", "k2", "k3", "k4")):
        j = res.param_names.index(name)
        assert abs(res.params[j] - D[i]) < res.sigma[j], name
    assert abs(res.rms_px / rms - 1) < 0.01  # cv2.fisheye's RMS is per 2-D point too


@pytest.fixture(scope="module")
def simulated():
    # cv2.fisheye cannot take points at or beyond 90 degrees: corners stay within 85 degrees.
    views = simulate_session("OPENCV_FISHEYE", TRUE, 800, 800, Board(), num_views=15, noise_px=0.3,
                             seed=11, max_theta_deg=85, fill=(0.25, 0.5), spread=0.95, margin_px=3)
    res = calibrate_views(views, 800, 800, model="OPENCV_FISHEYE", engine="ba", board=Board())
    return views, res


def test_simulated_180_degree_fisheye_agrees_with_cv2_fisheye_calibrate(simulated):
    views, res = simulated
    angles = []
    for v in views:
        pc = v.object_points @ v.rotation.T + v.translation
        angles.append(np.degrees(np.arctan2(np.linalg.norm(pc[:, :2], axis=1), pc[:, 2])).max())
    assert max(angles) > 70  # the session reaches deep into the fisheye field
    _compare(res, *_cv2_fisheye([v.object_points for v in views], [v.pixels for v in views], (800, 800)))


def test_simulated_fisheye_truth_is_within_three_sigma(simulated):
    _, res = simulated
    z = (res.params - TRUE) / res.sigma
    assert np.all(np.abs(z) < 3), dict(zip(res.param_names, z.round(2)))


def test_fisheye_views_touching_the_frame_edge_are_flagged(simulated):
    views, res = simulated
    margin = 0.02 * 800
    expect = {v.image for v in views if np.any((v.pixels < margin) | (v.pixels > 800 - 1 - margin))}
    flagged = {p["image"] for p in res.per_image if p["touches_edge"]}
    assert expect and flagged == expect
    assert any("touch the frame edge" in w for w in res.warnings)


@pytest.mark.slow
def test_real_fisheye_views_agree_with_cv2_fisheye_calibrate():
    paths = sorted(FISHEYE_DATA.glob("*.jpg"))
    assert len(paths) == 8
    board = Board("chessboard", 6, 9, 1.0)  # square size unknown; intrinsics do not depend on it
    dets = detect_images(paths, board)
    assert all(d.found for d in dets)
    res = calibrate_views(dets, 640, 640, model="OPENCV_FISHEYE", engine="dense", board=board)
    _compare(res, *_cv2_fisheye([board.object_points()[d.point_ids] for d in dets],
                                [d.pixels for d in dets], (640, 640)))
    assert res.rms_px < 0.5
