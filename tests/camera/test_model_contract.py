"""One contract test per registered model: a model is covered as soon as it is registered.

Independent references: the point's own direction (round trips), central finite differences
(Jacobians), a Python loop over single points (batching), eager evaluation (jit).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import list_models
from tests.camera._evaluate import FD_POINTS, evaluate_model
from tests.helpers import HEIGHT, WIDTH

MODELS = list_models()


@pytest.fixture(scope="module", params=MODELS, ids=lambda m: m.name)
def evaluated(request):
    return evaluate_model(request.param.name)


def test_every_point_in_domain_projects_validly_and_finitely(evaluated):
    model, params, pts, pix, out = evaluated
    assert out["valid"].all(), f"{model.name}: in-domain points flagged invalid"
    assert np.isfinite(out["uv"]).all()


def test_cam_ray_from_img_recovers_the_direction_of_the_projected_point(evaluated):
    model, params, pts, pix, out = evaluated
    unit = pts / np.linalg.norm(pts, axis=-1, keepdims=True)
    assert out["rays_pts_valid"].all()
    np.testing.assert_allclose(out["rays_pts"], unit, atol=1e-9)


def test_cam_from_img_is_the_point_on_z1_or_the_unit_ray(evaluated):
    model, params, pts, pix, out = evaluated
    if model.ray_kind == "plane":
        expected = pts[:, :2] / pts[:, 2:] if model.name != "BAL" else -pts[:, :2] / pts[:, 2:]
    else:
        expected = pts / np.linalg.norm(pts, axis=-1, keepdims=True)
    np.testing.assert_allclose(out["xy"], expected, atol=1e-9)


def test_whole_image_grid_round_trips_pixel_ray_pixel(evaluated):
    model, params, pts, pix, out = evaluated
    assert out["rays_valid"].all() and out["back_valid"].all(), f"{model.name}: pixels outside"
    assert np.abs(out["uv_back"] - pix).max() <= 1e-7
    np.testing.assert_allclose(np.linalg.norm(out["rays"], axis=-1), 1.0, atol=1e-12)


def test_projection_is_unchanged_when_the_point_is_scaled(evaluated):
    model, params, pts, pix, out = evaluated
    for uv2 in out["uv_scaled"]:
        np.testing.assert_allclose(uv2, out["uv"], atol=1e-9)


def test_autodiff_jacobians_agree_with_central_differences(evaluated):
    model, params, pts, pix, out = evaluated
    (jf_p, jf_x), (jr_p, jr_x) = out["jf"], out["jr"]
    np.testing.assert_allclose(jf_p, jr_p, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(jf_x, jr_x, rtol=1e-10, atol=1e-9)
    n_p, n_x = params.size, 3
    for k, i in enumerate(FD_POINTS):
        up = out["uv_params_fd"][k]
        fd_p = ((up[:n_p] - up[n_p:]) / (2 * out["p_steps"][:, None])).T
        ux = out["uv_points_fd"][k]
        fd_x = ((ux[:n_x] - ux[n_x:]) / (2 * out["x_steps"][k][:, None])).T
        np.testing.assert_allclose(jf_p[i], fd_p, atol=1e-5 * (1 + np.abs(jf_p[i]).max()))
        np.testing.assert_allclose(jf_x[i], fd_x, atol=1e-5 * (1 + np.abs(jf_x[i]).max()))


def test_vmap_equals_a_loop_and_jit_equals_eager(evaluated):
    model, params, pts, pix, out = evaluated
    p = jnp.asarray(params)
    for i in (0, 9):
        uv_i, valid_i = model.project(p, jnp.asarray(pts[i]))  # eager, single point
        np.testing.assert_allclose(np.asarray(uv_i), out["uv"][i], rtol=1e-14, atol=1e-12)
        assert bool(valid_i) == bool(out["valid"][i])


def test_optical_axis_maps_to_principal_point_with_finite_gradients(evaluated):
    model, params, pts, pix, out = evaluated
    assert bool(out["axis_valid"])
    if model.name == "METASHAPE_FRAME":
        expected = [WIDTH / 2 + params[1], HEIGHT / 2 + params[2]]
    elif model.name == "BAL":
        expected = [0.0, 0.0]
    elif model.name == "EQUIRECTANGULAR":
        expected = [params[0] / 2, params[1] / 2]
    else:
        expected = [params[model.index(n)] for n in model.principal_point_names]
    np.testing.assert_allclose(out["axis_uv"], expected, atol=1e-12)
    for a in out["special_jr"]:
        assert np.isfinite(a[:2]).all()


def test_points_behind_the_camera_are_invalid_with_finite_pixels_and_gradients(evaluated):
    model, params, pts, pix, out = evaluated
    assert not out["bad_valid"].any()
    assert np.isfinite(out["bad_uv"]).all()
    for a in out["special_jr"]:
        assert np.isfinite(a[2:]).all()


def test_back_hemisphere_is_valid_only_for_models_documented_to_reach_it(evaluated):
    """Fisheye, EUCM (alpha > 0.5), division (k < 0) and EQUIRECTANGULAR reach 100 degrees
    off-axis (``beyond_hemisphere``); perspective models do not."""
    model, params, pts, pix, out = evaluated
    if model.name == "BAL":  # looks down -z: covered by the behind-camera test
        return
    assert bool(out["wide_valid"]) == model.beyond_hemisphere


def test_initial_params_have_the_right_length_and_centre():
    for model in MODELS:
        p = model.initial_params(WIDTH, HEIGHT, 400.0)
        assert p.shape == (model.num_params,)
        assert np.isfinite(p).all()
        for n in model.focal_names:
            assert p[model.index(n)] == 400.0
        for n in model.metadata_names:
            assert p[model.index(n)] in (WIDTH, HEIGHT)
