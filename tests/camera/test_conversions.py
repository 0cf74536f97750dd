"""Conversions OpenCV distCoeffs <-> COLMAP OPENCV / FULL_OPENCV <-> Metashape frame, the
pixel-origin shift, and refits that report their pixel discrepancy."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.camera import img_from_cam, shift_pixel_origin
from jaxcal.camera.conversions import (PIXEL_ORIGIN, convert, metashape_to_opencv,
                                       opencv_to_metashape)
from jaxcal.io.opencv import (opencv_from_params, params_from_opencv, read_opencv_yaml,
                              write_opencv_yaml)
from tests.helpers import points_in_view

W, H = 640, 480
OPENCV_P = np.array([500.0, 505.0, 320.5, 240.25, -0.2, 0.05, 1e-3, -5e-4])
X = points_in_view(np.random.default_rng(21), 40, 35.0)


def test_pixel_origin_shift_is_half_a_pixel_from_opencv_to_colmap():
    """The same physical point: COLMAP coordinates are OpenCV's + 0.5 px."""
    assert PIXEL_ORIGIN["colmap"] - PIXEL_ORIGIN["opencv"] == 0.5
    p_colmap = shift_pixel_origin("OPENCV", OPENCV_P, +0.5)
    np.testing.assert_array_equal(p_colmap - OPENCV_P, [0, 0, 0.5, 0.5, 0, 0, 0, 0])
    uv_cv = np.asarray(img_from_cam("OPENCV", OPENCV_P, X)[0])
    uv_colmap = np.asarray(img_from_cam("OPENCV", p_colmap, X)[0])
    np.testing.assert_allclose(uv_colmap - uv_cv, 0.5, atol=1e-12)
    res = convert("OPENCV", OPENCV_P, "OPENCV", width=W, height=H, src_origin="opencv",
                  dst_origin="colmap")
    np.testing.assert_allclose(res.params, p_colmap, atol=0)
    assert res.exact and res.max_error_px < 1e-9


def test_opencv_dist_coeffs_map_to_colmap_order_and_back():
    K = np.array([[500.0, 0, 320.0], [0, 505.0, 240.0], [0, 0, 1]])
    d8 = np.array([-0.2, 0.05, 1e-3, -5e-4, 0.01, 0.02, 0.004, 0.001])
    name, p = params_from_opencv(K, d8, pixel_origin="colmap")
    assert name == "FULL_OPENCV"
    np.testing.assert_array_equal(p, np.r_[500.0, 505.0, 320.5, 240.5, d8])
    K2, d2, fisheye = opencv_from_params(name, p, pixel_origin="colmap")
    np.testing.assert_array_equal(K2, K)
    np.testing.assert_array_equal(d2, d8)
    assert not fisheye
    assert params_from_opencv(K, d8[:5] * [1, 1, 1, 1, 0], pixel_origin="opencv")[0] == "OPENCV"
    d14 = np.r_[d8, 1e-3, 0, 0, 0, 0.01, 0]
    assert params_from_opencv(K, d14, pixel_origin="opencv")[0] == "OPENCV_FULL14"
    name, p = params_from_opencv(K, d8[:4], pixel_origin="opencv", fisheye=True)
    assert name == "OPENCV_FISHEYE"
    _, d_fe, fisheye = opencv_from_params(name, p, pixel_origin="opencv")
    assert fisheye and d_fe.size == 4


def test_simple_models_export_to_opencv_with_zeros():
    K, d, _ = opencv_from_params("SIMPLE_RADIAL", [400.0, 320.0, 240.0, -0.1], pixel_origin="opencv")
    np.testing.assert_array_equal(K, [[400, 0, 320], [0, 400, 240], [0, 0, 1]])
    np.testing.assert_array_equal(d, [-0.1, 0, 0, 0, 0])


def test_opencv_rejects_skew_and_models_without_equivalent():
    with pytest.raises(ValueError, match="no skew"):
        params_from_opencv([[500, 1.0, 320], [0, 500, 240], [0, 0, 1]], np.zeros(5),
                           pixel_origin="opencv")
    with pytest.raises(ValueError, match="4, 5, 8, 12 or 14"):
        params_from_opencv(np.eye(3), np.zeros(6), pixel_origin="opencv")
    with pytest.raises(ValueError, match="no OpenCV equivalent"):
        opencv_from_params("EUCM", [250, 250, 320, 240, 0.6, 1.1], pixel_origin="opencv")
    with pytest.raises(ValueError, match="pixel_origin"):
        opencv_from_params("OPENCV", OPENCV_P, pixel_origin="center")


def test_opencv_to_metashape_is_exact_with_p1_p2_swapped():
    """Pixels of the OpenCV camera (OpenCV origin) + 0.5 == Metashape pixels (centre origin)."""
    fx, fy, cx, cy, k1, k2, p1, p2 = OPENCV_P
    ms = opencv_to_metashape(fx, fy, cx, cy, k1, k2, p1, p2, 0.01, width=W, height=H)
    assert ms[9] == p2 and ms[10] == p1  # P1 = p2, P2 = p1
    full = np.r_[OPENCV_P, 0.01, 0, 0, 0]
    uv_cv = np.asarray(img_from_cam("FULL_OPENCV", full, X)[0])
    uv_ms = np.asarray(img_from_cam("METASHAPE_FRAME", ms, X)[0])
    np.testing.assert_allclose(uv_ms, uv_cv + 0.5, atol=1e-9)
    K, d = metashape_to_opencv(ms)
    np.testing.assert_allclose(np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], d],
                               np.r_[OPENCV_P, 0.01], atol=1e-12)


def test_convert_chain_opencv_metashape_full_opencv_is_exact():
    r1 = convert("OPENCV", OPENCV_P, "METASHAPE_FRAME", width=W, height=H, src_origin="opencv",
                 dst_origin="metashape")
    assert r1.exact and r1.max_error_px < 1e-9
    r2 = convert("METASHAPE_FRAME", r1.params, "FULL_OPENCV", width=W, height=H,
                 src_origin="metashape", dst_origin="opencv")
    assert r2.exact and r2.max_error_px < 1e-9
    np.testing.assert_allclose(r2.params[:8], OPENCV_P, atol=1e-12)
    np.testing.assert_allclose(r2.params[8:], 0, atol=0)


def test_convert_refits_where_no_exact_mapping_exists_and_reports_the_discrepancy():
    # Metashape skew b2 and k4 have no OpenCV counterpart: least-squares refit.
    ms = np.array([500.0, 3.5, -2.25, 0.4, 0.3, -0.15, 0.05, -0.01, 0.002, 2e-4, -4e-4, W, H])
    res = convert("METASHAPE_FRAME", ms, "OPENCV_FULL14", width=W, height=H,
                  src_origin="metashape", dst_origin="opencv", grid=11)
    assert not res.exact
    uv_ms = np.asarray(img_from_cam("METASHAPE_FRAME", ms, X)[0])
    uv_cv = np.asarray(img_from_cam("OPENCV_FULL14", res.params, X)[0])
    err = np.abs(uv_cv + 0.5 - uv_ms).max()
    assert res.max_error_px < 0.5  # skew b2 = 0.3 px per unit y is only approximable
    assert err <= res.max_error_px * 1.5 + 1e-9  # the report is honest off the grid too


def test_opencv_yaml_round_trips_through_cv2_filestorage(tmp_path):
    K = np.array([[500.0, 0, 320.0], [0, 505.0, 240.0], [0, 0, 1]])
    d = np.array([-0.2, 0.05, 1e-3, -5e-4, 0.01])
    path = tmp_path / "cam.yml"
    write_opencv_yaml(path, K, d, W, H)
    back = read_opencv_yaml(path)
    np.testing.assert_array_equal(back["camera_matrix"], K)
    np.testing.assert_array_equal(back["dist_coeffs"], d)
    assert (back["width"], back["height"]) == (W, H)
    with pytest.raises(FileExistsError, match="overwrite"):
        write_opencv_yaml(path, K, d, W, H)
