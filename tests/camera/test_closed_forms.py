"""FOV, division, EUCM and equirectangular models against numpy transcriptions of their
published closed forms, including where COLMAP approximates (FOV near the axis) or stops
(beyond 90 degrees)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.camera import cam_from_img, cam_ray_from_img, img_from_cam

W, H = 640, 480


def _fov_numpy(params, X):
    fx, fy, cx, cy, w = params
    xy = X[:, :2] / X[:, 2:]
    r = np.linalg.norm(xy, axis=-1, keepdims=True)
    rd = np.arctan(2 * r * np.tan(w / 2)) / w
    return np.array([fx, fy]) * xy * rd / r + np.array([cx, cy])


@pytest.mark.parametrize("omega", [0.9, 1e-3])
def test_fov_is_the_exact_devernay_faugeras_formula_also_near_the_axis(omega):
    params = np.array([300.0, 301.0, 320.5, 240.25, omega])
    rng = np.random.default_rng(31)
    r = np.r_[1e-6, 1e-4, 5e-3, rng.uniform(0.01, 1.0, 8)]  # COLMAP uses series for r^2 < 1e-4
    phi = rng.uniform(-np.pi, np.pi, r.size)
    X = np.stack([r * np.cos(phi), r * np.sin(phi), np.ones_like(r)], -1) * 2.0
    uv, valid = img_from_cam("FOV", params, X)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(uv), _fov_numpy(params, X), rtol=0, atol=1e-10)
    xy = np.asarray(cam_from_img("FOV", params, np.asarray(uv)))
    np.testing.assert_allclose(xy, X[:, :2] / X[:, 2:], rtol=1e-10, atol=1e-14)


def test_division_model_reaches_beyond_90_degrees_and_unprojects_in_closed_form():
    """Fitzgibbon: the ray of normalized point m is (m, 1 + k |m|^2)."""
    params = np.array([300.0, 302.0, 320.5, 240.25, -0.15])
    m = np.array([[0.2, -0.1], [1.5, 0.3], [2.5, 1.0], [3.0, -2.0]])  # last two: 1 + k r^2 < 0
    rays = np.c_[m, 1 - 0.15 * np.sum(m * m, -1)]
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    pix = m * params[:2] + params[2:4]
    got, valid = cam_ray_from_img("DIVISION", params, pix)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(got), rays, atol=1e-14)
    xy = np.asarray(cam_from_img("DIVISION", params, pix[:2]))  # pycolmap's x/z, y/z in front
    np.testing.assert_allclose(xy, rays[:2, :2] / rays[:2, 2:], atol=1e-13)
    uv, valid = img_from_cam("DIVISION", params, rays * 3.0)
    assert np.asarray(valid).all() and (rays[2:, 2] < 0).all()
    np.testing.assert_allclose(np.asarray(uv), pix, atol=1e-9)


def test_eucm_domain_is_z_greater_than_minus_w_d():
    """Usenko et al. 2018: valid iff z > -w d, w = (1 - alpha) / alpha for alpha > 0.5."""
    alpha, beta = 0.6, 1.1
    params = np.array([250.0, 251.0, 320.5, 240.25, alpha, beta])
    w = (1 - alpha) / alpha
    ang = np.deg2rad(np.linspace(0, 179, 180))
    X = np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], -1)
    d = np.sqrt(beta * X[:, 0] ** 2 + X[:, 2] ** 2)
    _, valid = img_from_cam("EUCM", params, X)
    np.testing.assert_array_equal(np.asarray(valid), X[:, 2] > -w * d)
    uv, _ = img_from_cam("EUCM", params, X[:3])
    den = alpha * d[:3] + (1 - alpha) * X[:3, 2]
    np.testing.assert_allclose(np.asarray(uv)[:, 0], 250.0 * X[:3, 0] / den + 320.5, atol=1e-10)


def test_equirectangular_maps_the_axes_to_their_documented_pixels():
    params = np.array([float(W), float(H)])
    dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [-1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0],
                     [0, 0, -1.0]])
    uv, valid = img_from_cam("EQUIRECTANGULAR", params, dirs)
    assert np.asarray(valid).all()
    expected = [[W / 2, H / 2], [3 * W / 4, H / 2], [W / 4, H / 2], [None, 0.0], [None, H],
                [W, H / 2]]
    for got, exp in zip(np.asarray(uv), expected):
        if exp[0] is not None:
            assert np.isclose(got[0], exp[0], atol=1e-9) or (exp[0] == W and np.isclose(got[0], 0))
        assert np.isclose(got[1], exp[1], atol=1e-9)
    rays = np.asarray(cam_from_img("EQUIRECTANGULAR", params, np.asarray(uv)[:3]))
    np.testing.assert_allclose(rays, dirs[:3], atol=1e-12)
