"""BAL/Snavely and Metashape frame models against direct numpy transcriptions of their
published formulas, and Metashape's p1/p2 swap relative to OpenCV pinned."""

from __future__ import annotations

import numpy as np

from jaxcal.camera import cam_from_img, img_from_cam
from tests.helpers import points_in_view


def _snavely_numpy(f, k1, k2, X):
    """Bundler / BAL (Snavely): P = -X / X_z, r2 = |P|^2, p = f (1 + k1 r2 + k2 r2^2) P."""
    P = -X[:, :2] / X[:, 2:]
    r2 = np.sum(P * P, -1, keepdims=True)
    return f * (1 + k1 * r2 + k2 * r2 * r2) * P


def test_bal_matches_the_snavely_formula_and_looks_down_minus_z():
    rng = np.random.default_rng(3)
    X = points_in_view(rng, 50, 30.0) * np.array([1.0, 1.0, -1.0])
    params = np.array([812.3, -0.08, 0.012])
    uv, valid = img_from_cam("BAL", params, X)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(uv), _snavely_numpy(*params, X), rtol=0, atol=1e-9)
    _, valid_front = img_from_cam("BAL", params, X * np.array([1.0, 1.0, -1.0]))
    assert not np.asarray(valid_front).any()  # +z is behind a BAL camera
    back = np.asarray(cam_from_img("BAL", params, np.asarray(uv)))
    np.testing.assert_allclose(back, -X[:, :2] / X[:, 2:], atol=1e-12)


def _metashape_numpy(params, X):
    """Agisoft Metashape User Manual, frame camera: offsets from the image centre, b1 b2,
    k1..k4, and p1 on (r^2 + 2x^2) in x (OpenCV's p2)."""
    f, cx, cy, b1, b2, k1, k2, k3, k4, p1, p2, w, h = params
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3 + k4 * r2**4
    xd = x * rad + p1 * (r2 + 2 * x * x) + 2 * p2 * x * y
    yd = y * rad + p2 * (r2 + 2 * y * y) + 2 * p1 * x * y
    return np.stack([w * 0.5 + cx + xd * f + xd * b1 + yd * b2, h * 0.5 + cy + yd * f], -1)


MS = np.array([1500.0, 12.5, -8.25, 0.6, -0.3, -0.11, 0.04, -0.006, 0.0005, 3e-4, -7e-4,
               4000.0, 3000.0])


def test_metashape_frame_matches_the_manual_formula():
    rng = np.random.default_rng(4)
    X = points_in_view(rng, 50, 40.0)
    uv, valid = img_from_cam("METASHAPE_FRAME", MS, X)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(uv), _metashape_numpy(MS, X), rtol=0, atol=1e-9)


def test_metashape_p1_p2_are_opencv_p2_p1():
    """Same camera in both models (b = 0, k3 = k4 = 0): Metashape (p1, p2) = (a, b) is OpenCV
    (p1, p2) = (b, a), principal point w/2 + cx, h/2 + cy (same pixel origin)."""
    f, cx, cy, k1, k2, a, b, w, h = 1500.0, 12.5, -8.25, -0.11, 0.04, 3e-4, -7e-4, 4000.0, 3000.0
    ms = np.array([f, cx, cy, 0, 0, k1, k2, 0, 0, a, b, w, h])
    ocv_swapped = np.array([f, f, w / 2 + cx, h / 2 + cy, k1, k2, b, a])
    ocv_unswapped = np.array([f, f, w / 2 + cx, h / 2 + cy, k1, k2, a, b])
    X = points_in_view(np.random.default_rng(5), 40, 40.0)
    uv_ms = np.asarray(img_from_cam("METASHAPE_FRAME", ms, X)[0])
    uv_cv = np.asarray(img_from_cam("OPENCV", ocv_swapped, X)[0])
    np.testing.assert_allclose(uv_ms, uv_cv, atol=1e-9)
    uv_wrong = np.asarray(img_from_cam("OPENCV", ocv_unswapped, X)[0])
    assert np.abs(uv_ms - uv_wrong).max() > 0.1  # the swap matters at this size


def test_metashape_unprojection_inverts_its_projection():
    X = points_in_view(np.random.default_rng(6), 30, 40.0)
    uv = np.asarray(img_from_cam("METASHAPE_FRAME", MS, X)[0])
    xy = np.asarray(cam_from_img("METASHAPE_FRAME", MS, uv))
    np.testing.assert_allclose(xy, X[:, :2] / X[:, 2:], atol=1e-12)


def test_brown_is_metashape_frame_with_an_absolute_principal_point_and_no_k4():
    brown = np.array([1500.0, 2012.5, 1491.75, -0.11, 0.04, -0.006, 3e-4, -7e-4, 0.6, -0.3])
    c, xp, yp, K1, K2, K3, P1, P2, B1, B2 = brown
    ms = np.array([c, xp - 2000.0, yp - 1500.0, B1, B2, K1, K2, K3, 0.0, P1, P2, 4000.0, 3000.0])
    X = points_in_view(np.random.default_rng(7), 40, 40.0)
    uv, valid = img_from_cam("BROWN", brown, X)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(uv), _metashape_numpy(ms, X), rtol=0, atol=1e-9)
    xy = np.asarray(cam_from_img("BROWN", brown, np.asarray(uv)))
    np.testing.assert_allclose(xy, X[:, :2] / X[:, 2:], atol=1e-12)
