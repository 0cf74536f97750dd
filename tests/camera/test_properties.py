"""Property tests (hypothesis) on random plausible cameras and points in view: projection is
unchanged when the point is scaled, and pixel -> ray -> pixel returns the pixel. One jitted
function per model, so each example costs microseconds after the first."""

from __future__ import annotations

import functools

import jax
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcal.camera import cam_ray_from_img, img_from_cam

SETTINGS = settings(deadline=None, max_examples=10, derandomize=True)  # reproducible in CI


@functools.lru_cache(maxsize=None)
def _check(name):
    def f(params, point, lam):
        uv, valid = img_from_cam(name, params, point)
        uv_scaled, _ = img_from_cam(name, params, lam * point)
        ray, rvalid = cam_ray_from_img(name, params, uv)
        uv_back, _ = img_from_cam(name, params, ray)
        return uv, valid, uv_scaled, ray, rvalid, uv_back

    return jax.jit(f)


def _direction(theta_deg, phi):
    t = np.deg2rad(theta_deg)
    return np.array([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.cos(t)])


opencv_params = st.builds(
    lambda f, a, cx, cy, k1, k2, p1, p2: np.array([f, f * a, cx, cy, k1, k2, p1, p2]),
    st.floats(300, 2000), st.floats(0.98, 1.02), st.floats(300, 340), st.floats(220, 260),
    st.floats(-0.3, 0.1), st.floats(0.0, 0.05), st.floats(-2e-3, 2e-3), st.floats(-2e-3, 2e-3))
fisheye_params = st.builds(
    lambda f, cx, cy, k1, k2, k3, k4: np.array([f, f, cx, cy, k1, k2, k3, k4]),
    # monotone theta_d(theta) up to 100 deg for every draw: d theta_d / d theta >= 0.26
    st.floats(150, 400), st.floats(300, 340), st.floats(220, 260), st.floats(0.0, 0.1),
    st.floats(-0.01, 0.01), st.floats(-1e-3, 1e-3), st.floats(-1e-4, 1e-4))


@SETTINGS
@given(opencv_params, st.floats(0, 30), st.floats(-np.pi, np.pi), st.floats(0.2, 50),
       st.floats(0.01, 100))
def test_opencv_projection_is_scale_invariant_and_round_trips(params, theta, phi, depth, lam):
    point = depth * _direction(theta, phi)
    uv, valid, uv_scaled, ray, rvalid, uv_back = _check("OPENCV")(params, point, lam)
    assert bool(valid) and bool(rvalid)
    np.testing.assert_allclose(np.asarray(uv_scaled), np.asarray(uv), atol=1e-9)
    np.testing.assert_allclose(np.asarray(ray), point / np.linalg.norm(point), atol=1e-10)
    np.testing.assert_allclose(np.asarray(uv_back), np.asarray(uv), atol=1e-7)


@SETTINGS
@given(fisheye_params, st.floats(0, 100), st.floats(-np.pi, np.pi), st.floats(0.2, 50),
       st.floats(0.01, 100))
def test_fisheye_projection_is_scale_invariant_and_round_trips_past_90_deg(params, theta, phi,
                                                                           depth, lam):
    point = depth * _direction(theta, phi)
    uv, valid, uv_scaled, ray, rvalid, uv_back = _check("OPENCV_FISHEYE")(params, point, lam)
    assert bool(valid) and bool(rvalid)
    np.testing.assert_allclose(np.asarray(uv_scaled), np.asarray(uv), atol=1e-9)
    np.testing.assert_allclose(np.asarray(ray), point / np.linalg.norm(point), atol=1e-10)
    np.testing.assert_allclose(np.asarray(uv_back), np.asarray(uv), atol=1e-7)
