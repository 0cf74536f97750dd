"""Pixel -> ray -> pixel over the whole image, corners included, at strong distortion, and
the derivatives of the iterative inverse (implicit function theorem) against finite
differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import cam_from_img, cam_ray_from_img, img_from_cam
from tests.helpers import finite_difference_jacobian, image_grid

W, H = 640, 480
# 90-degree diagonal field of view with k1 = -0.3: the corner rays are at ~44.8 deg, just inside
# the fold of r (1 - 0.3 r^2) at r = 1.054, where Newton needs its trust region most.
OPENCV_STRONG = np.array([572.0, 572.0, 320.0, 240.0, -0.3, 0.0, 0.0, 0.0])
OPENCV_STRONG_TAN = np.array([572.0, 574.0, 321.0, 239.0, -0.3, 0.02, 1e-3, -1e-3])


def _fisheye_180(size=640):
    """OPENCV_FISHEYE whose image circle (diameter = image width) is exactly 180 degrees."""
    k = np.array([0.03, -0.005, 0.001, -1e-4])
    t = np.pi / 2
    theta_d = t * (1 + k[0] * t**2 + k[1] * t**4 + k[2] * t**6 + k[3] * t**8)
    f = (size / 2) / theta_d
    return np.r_[f, f, size / 2, size / 2, k]


def _round_trip(name, params, pixels):
    rays, valid = cam_ray_from_img(name, params, pixels)
    uv, uv_valid = img_from_cam(name, params, rays)
    return np.asarray(rays), np.asarray(valid) & np.asarray(uv_valid), np.asarray(uv)


@pytest.mark.parametrize("params", [OPENCV_STRONG, OPENCV_STRONG_TAN], ids=["k1", "k1_k2_p1_p2"])
def test_opencv_k1_minus_0p3_at_90_deg_round_trips_every_pixel_within_1e7_px(params):
    pix = image_grid(W, H, n=33)
    rays, valid, uv = _round_trip("OPENCV", params, pix)
    assert valid.all()
    assert np.abs(uv - pix).max() <= 1e-7
    corner_angle = np.degrees(np.arccos(rays[:, 2])).max()
    assert corner_angle > 42.0  # the test really reaches the strong-distortion corners


def test_fisheye_180_deg_round_trips_every_pixel_in_the_image_circle_within_1e7_px():
    params = _fisheye_180()
    pix = image_grid(640, 640, n=33)
    inside = np.hypot(pix[:, 0] - 320, pix[:, 1] - 320) <= 320
    rays, valid, uv = _round_trip("OPENCV_FISHEYE", params, pix[inside])
    assert valid.all()
    assert np.abs(uv - pix[inside]).max() <= 1e-7
    # the rim is 90 deg off-axis: a full 180 deg field of view
    assert np.isclose(np.degrees(np.arccos(rays[:, 2].min())), 90.0, atol=1e-6)


def test_fisheye_projects_rays_at_and_beyond_90_degrees():
    params = _fisheye_180()
    ang = np.deg2rad([89.0, 90.0, 95.0, 120.0])
    pts = np.stack([np.sin(ang), np.zeros(4), np.cos(ang)], -1)
    uv, valid = img_from_cam("OPENCV_FISHEYE", params, pts)
    assert np.asarray(valid).all()
    r = np.asarray(uv)[:, 0] - params[2]
    assert np.all(np.diff(r) > 0)  # radius grows with theta past 90 degrees
    assert np.isclose(r[1], 320.0, atol=1e-9)


def test_pixels_past_the_fold_are_flagged_invalid_not_nan():
    # r (1 - 0.3 r^2) peaks at r_d = 0.703: a pixel at r_d = 0.8 has no inverse.
    pix = np.array([[320.0 + 0.8 * 572.0, 240.0]])
    rays, valid = cam_ray_from_img("OPENCV", OPENCV_STRONG, pix)
    assert not np.asarray(valid).any()
    assert np.isfinite(np.asarray(rays)).all()


@pytest.mark.parametrize(
    "name, params, pixel",
    [("OPENCV", OPENCV_STRONG_TAN, [630.0, 15.0]),
     ("OPENCV_FISHEYE", _fisheye_180(), [600.0, 330.0]),
     ("METASHAPE_FRAME", np.array([500.0, 3.5, -2.2, 0.4, -0.2, -0.15, 0.05, -0.01, 0.001, 2e-4,
                                   -4e-4, 640.0, 480.0]), [610.0, 20.0])],
)
def test_cam_from_img_derivatives_agree_with_central_differences(name, params, pixel):
    f = jax.jit(lambda p, uv: cam_from_img(name, p, uv))
    pixel = np.array(pixel)
    jp, ju = jax.jacfwd(f, argnums=(0, 1))(params, pixel)
    jp_rev = jax.jacrev(f, argnums=0)(params, pixel)
    fd_p = finite_difference_jacobian(lambda p: f(p, pixel), params, h=1e-6)
    fd_u = finite_difference_jacobian(lambda u: f(params, u), pixel, h=1e-4)
    np.testing.assert_allclose(np.asarray(jp), np.asarray(jp_rev), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(jp), fd_p, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(ju), fd_u, rtol=1e-6, atol=1e-10)


def test_cam_from_img_gradient_is_finite_at_the_principal_point_for_fisheye():
    params = _fisheye_180()
    g = jax.grad(lambda uv: jnp.sum(cam_from_img("OPENCV_FISHEYE", params, uv)))(
        jnp.array([320.0, 320.0]))
    assert np.isfinite(np.asarray(g)).all()
