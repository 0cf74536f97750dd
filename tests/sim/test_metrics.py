"""Dome metrics (paraboloid fit, sign, law) and the dome law's geometry without a solver."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcal.report import metrics as M
from jaxcal.sim import BlockDesign, simulate_block
from jaxcal.sim.block import _project, _rodrigues


@settings(deadline=None, max_examples=10)
@given(st.floats(-1, 1), st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3), st.floats(-1e-4, 1e-4))
def test_paraboloid_fit_recovers_the_coefficients(a, b, c, d):
    g = np.linspace(-100, 100, 7)
    x, y = np.meshgrid(g, g)
    xy = np.column_stack([x.ravel(), y.ravel()])
    dz = a + b * xy[:, 0] + c * xy[:, 1] + d * (xy**2).sum(1)
    fit = M.fit_paraboloid(xy, dz)
    assert np.allclose([fit["a"], fit["b"], fit["c"], fit["d"]], [a, b, c, d], atol=1e-10)


def test_a_raised_centre_is_a_positive_dome_and_a_sag_a_bowl():
    g = np.linspace(-50, 50, 5)
    x, y = np.meshgrid(g, g)
    xy = np.column_stack([x.ravel(), y.ravel()])
    dz = 0.3 * (1 - (xy**2).sum(1) / 50**2)  # centre 0.3 m above the points at radius 50 m
    m = M.dome_metrics(np.column_stack([xy, 0 * dz]), dz, width_m=100.0, height_m=50.0)
    assert np.isclose(m["dome_amplitude_m"], 0.3) and m["dome_shape"] == "dome"
    assert np.isclose(m["dome_percent_of_height"], 0.6)
    m = M.dome_metrics(np.column_stack([xy, 0 * dz]), -dz, width_m=100.0, height_m=50.0)
    assert np.isclose(m["dome_amplitude_m"], -0.3) and m["dome_shape"] == "bowl"


def test_dome_law_prediction_is_dk1_d2_over_4h():
    assert np.isclose(M.predicted_dome_m(0.005, 200.0, 100.0), 0.5)
    assert np.isclose(M.predicted_dome_m(-0.01, 150.0, 60.0), -0.9375)


def test_checkpoint_errors_report_horizontal_and_vertical_rmse():
    true = np.zeros((4, 3))
    est = np.array([[0.03, 0.04, 0.1], [-0.03, -0.04, -0.1], [0, 0, 0.1], [0, 0, -0.1]])
    e = M.checkpoint_errors(est, true)
    assert np.isclose(e["z_rmse_m"], 0.1) and np.isclose(e["xy_rmse_m"], np.sqrt(0.05**2 / 2))
    assert np.isclose(e["z_mean_m"], 0.0)


@pytest.mark.parametrize("dk1", [0.005, -0.005])
def test_a_wrong_k1_is_absorbed_by_a_sphere_of_radius_h_over_2dk1(dk1):
    """The dome law's geometry, independent of any solver: the block bent onto a sphere of
    radius R = H / (2 dk1) (cameras moved and tilted with it) and imaged with k1 + dk1 gives
    the true images to a small fraction of a pixel, while the flat block does not; the
    sphere's centre is higher than its edges (a dome) for dk1 > 0."""
    from jaxcal.geometry import so3

    b = simulate_block(BlockDesign(width_m=160.0, length_m=160.0, height_m=80.0, num_tie_points=200))
    H = b.design.height_m
    R = H / (2 * dk1)

    def bend(P):
        rho = np.hypot(P[:, 0], P[:, 1])
        phi = rho / R
        s = np.where(rho > 0, np.sin(phi) / np.where(rho > 0, rho, 1.0), 1.0 / R)
        r = R + P[:, 2]
        return np.column_stack([r * s * P[:, 0], r * s * P[:, 1], r * np.cos(phi) - R])

    R_cw = np.asarray(so3.matrix_from_quat(b.quat_wxyz))
    R_wc = np.transpose(R_cw, (0, 2, 1))
    tilt = [(_rodrigues(np.array([-c[1], c[0], 0.0]) / R) if np.hypot(*c[:2]) > 0 else np.eye(3)) for c in b.centers]
    R_wc2 = np.array([T @ Rw for T, Rw in zip(tilt, R_wc)])
    R_cw2 = np.transpose(R_wc2, (0, 2, 1))
    C2 = bend(b.centers)
    t2 = -np.einsum("iab,ib->ia", R_cw2, C2)
    p = b.intrinsics.copy()
    p[4] += dk1  # FULL_OPENCV k1
    uv_bent, _, _ = _project(b.model, p, R_cw2, t2, bend(b.points))
    uv_flat, _, _ = _project(b.model, p, R_cw, b.translation, b.points)
    rms = lambda uv: np.sqrt(np.mean(np.sum((uv[b.obs_image, b.obs_point] - b.obs_pixels) ** 2, 1)))  # noqa: E731
    assert rms(uv_bent) < 0.2 < 2.0 < rms(uv_flat)
    X = bend(b.check_xyz)
    fit = M.fit_paraboloid(b.check_xyz[:, :2], X[:, 2] - b.check_xyz[:, 2])
    amp = M.dome_amplitude_m(fit["d"], b.design.width_m)
    assert np.isclose(amp, M.predicted_dome_m(dk1, b.design.width_m, H), rtol=0.02)


def test_checkpoint_triangulation_recovers_noise_free_points():
    import jax.numpy as jnp

    from jaxcal.geometry.triangulate import triangulate
    from jaxcal.sim.checkpoints import CHECKPOINT_ITERATIONS

    b = simulate_block(BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=100, check_per_side=3))
    img = np.asarray(b.check_obs_image)
    params = np.broadcast_to(b.intrinsics, (len(img), len(b.intrinsics)))
    X = triangulate(b.model, jnp.asarray(params), jnp.asarray(b.quat_wxyz)[img], jnp.asarray(b.translation)[img],
                    jnp.asarray(b.check_obs_pixels), jnp.asarray(b.check_obs_point), len(b.check_xyz),
                    iterations=CHECKPOINT_ITERATIONS, points0=jnp.asarray(b.check_xyz) + 0.7)["points"]
    np.testing.assert_allclose(np.asarray(X), b.check_xyz, atol=1e-8)
