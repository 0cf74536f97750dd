"""Shared fixtures for the calibration tests: the 13 OpenCV sample images (9x6 chessboard),
detected once, calibrated once by jaxcal and once by cv2 on the same detections."""

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "opencv_chessboard"


@pytest.fixture(scope="session")
def sample_paths():
    paths = sorted(DATA.glob("left*.jpg"))
    assert len(paths) == 13
    return paths


@pytest.fixture(scope="session")
def board():
    from jaxcal.calib import Board

    return Board("chessboard", 9, 6, 0.025)


@pytest.fixture(scope="session")
def sample_detections(sample_paths, board):
    from jaxcal.calib import detect_images

    return detect_images(sample_paths, board, detector="classic")


@pytest.fixture(scope="session")
def sample_result(sample_detections, board):
    """jaxcal calibration (OPENCV = fx fy cx cy k1 k2 p1 p2) through jaxcal.ba.solve."""
    from jaxcal.calib import calibrate_views

    return calibrate_views(sample_detections, 640, 480, model="OPENCV", board=board, engine="ba",
                           holdout=3)


@pytest.fixture(scope="session")
def cv2_reference(sample_detections, board):
    """cv2.calibrateCameraExtended on the same detections, model matched by CALIB_FIX_K3."""
    import cv2

    obj = [board.object_points()[d.point_ids].astype(np.float32) for d in sample_detections]
    img = [d.pixels.astype(np.float32).reshape(-1, 1, 2) for d in sample_detections]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    rms, K, dist, rvecs, tvecs, sd_intr, sd_extr, per_view = cv2.calibrateCameraExtended(
        obj, img, (640, 480), None, None, flags=cv2.CALIB_FIX_K3, criteria=crit)
    return dict(rms=rms, K=K, dist=dist.ravel(), sd=sd_intr.ravel(), per_view=per_view.ravel(),
                rvecs=rvecs, tvecs=tvecs, obj=obj, img=img)
