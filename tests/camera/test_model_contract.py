"""One contract test per registered model: a model is covered as soon as it is registered.

Independent references: the point's own direction (round trips), central finite differences
(Jacobians), a Python loop over single points (batching), eager evaluation (jit).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import cam_from_img, cam_ray_from_img, get_model, img_from_cam, list_models
from tests.helpers import HEIGHT, WIDTH, finite_difference_jacobian, image_grid, typical_params

MODELS = list_models()


def _points(model):
    """In-domain points at depths 0.5, 1 and 2 (BAL: in front is -z)."""
    rng = np.random.default_rng(7)
    wide = model.ray_kind == "unit"
    ang = np.deg2rad(rng.uniform(0, 80 if wide else 30, 6))
    phi = rng.uniform(-np.pi, np.pi, 6)
    dirs = np.stack([np.sin(ang) * np.cos(phi), np.sin(ang) * np.sin(phi), np.cos(ang)], -1)
    pts = np.concatenate([d * dirs for d in (0.5, 1.0, 2.0)])
    if model.name == "BAL":
        pts[:, 2] *= -1
    return pts


def _pixels(model):
    grid = image_grid(WIDTH, HEIGHT, n=7)
    if model.name == "BAL":  # BAL pixels are relative to the image centre
        grid = grid - np.array([WIDTH / 2, HEIGHT / 2])
    return grid


FD_POINTS = (0, 7, 15)
FD_STEP = 1e-7


def _bad_points(model):
    """Points outside the model's domain (behind the camera, zero, non-finite)."""
    if model.name == "BAL":
        bad = [[0.1, 0.2, 1.0], [0.0, 0.0, 0.0]]
    elif model.name == "EQUIRECTANGULAR":
        bad = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # the whole sphere is its domain; only 0 is not
    elif model.ray_kind == "unit":
        bad = [[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]
    else:
        bad = [[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.3, 0.1, 0.0]]
    return np.array(bad + [[np.nan, 0.0, 1.0], [np.inf, 0.0, 1.0]])


def _perturbations(x, h):
    """(2 n, n) rows x + h_i e_i, x - h_i e_i with h_i = h max(1, |x_i|), and the steps."""
    steps = h * np.maximum(1.0, np.abs(x))
    eye = np.eye(x.size) * steps
    return np.concatenate([x + eye, x - eye]), steps


@functools.lru_cache(maxsize=None)
def _compiled(name):
    """One jitted function per model returning everything the contract checks (one compile)."""
    model = get_model(name)
    proj = lambda p, x: model.project(p, x)[0]  # noqa: E731

    def f(params, points, pixels, bad, params_fd, points_fd, axis_pts, wide_pt):
        # Few, large calls: one compile of each building block keeps the suite fast.
        n, n_fd, n_bad = len(points), points_fd.shape[0] * points_fd.shape[1], len(bad)
        all_pts = jnp.concatenate([points, 0.3 * points, 7.0 * points,
                                   points_fd.reshape(-1, 3), bad, axis_pts, wide_pt[None]])
        uv_all, valid_all = img_from_cam(model, params, all_pts)
        out = {"uv": uv_all[:n], "valid": valid_all[:n],
               "uv_scaled": jnp.stack([uv_all[n:2 * n], uv_all[2 * n:3 * n]])}
        k = 3 * n
        out["uv_points_fd"] = uv_all[k:k + n_fd].reshape(points_fd.shape[:2] + (2,))
        k += n_fd
        out["bad_uv"], out["bad_valid"] = uv_all[k:k + n_bad], valid_all[k:k + n_bad]
        k += n_bad
        out["axis_uv"], out["axis_valid"] = uv_all[k], valid_all[k]
        out["wide_valid"] = valid_all[-1]
        pix_all = jnp.concatenate([out["uv"], pixels])
        out["xy"] = cam_from_img(model, params, pix_all)[:n]
        rays, rvalid = cam_ray_from_img(model, params, pix_all)
        out["rays_pts"], out["rays_pts_valid"] = rays[:n], rvalid[:n]
        out["rays"], out["rays_valid"] = rays[n:], rvalid[n:]
        out["uv_back"], out["back_valid"] = img_from_cam(model, params, out["rays"])
        jac = functools.partial(jax.vmap, in_axes=(None, 0))
        out["jf"] = jac(jax.jacfwd(proj, argnums=(0, 1)))(params, points)
        special = jnp.concatenate([axis_pts, bad[:-2]])  # finite gradients there
        jr = jac(jax.jacrev(proj, argnums=(0, 1)))(params, jnp.concatenate([points, special]))
        out["jr"] = (jr[0][:n], jr[1][:n])
        out["special_jr"] = (jr[0][n:], jr[1][n:])
        pts_sel = points[jnp.array(FD_POINTS)]
        out["uv_params_fd"] = img_from_cam(model, params_fd, pts_sel[:, None, :])[0]
        return out

    return jax.jit(f)


@pytest.fixture(scope="module", params=MODELS, ids=lambda m: m.name)
def evaluated(request):
    model = request.param
    params = typical_params(model)
    pts, pix = _points(model), _pixels(model)
    params_fd, p_steps = _perturbations(params, FD_STEP)
    params_fd = np.broadcast_to(params_fd, (len(FD_POINTS),) + params_fd.shape)
    pfd = [_perturbations(pts[i], FD_STEP) for i in FD_POINTS]
    points_fd, x_steps = np.stack([q[0] for q in pfd]), np.stack([q[1] for q in pfd])
    axis = np.array([0.0, 0.0, -1.0 if model.name == "BAL" else 1.0])
    axis_pts = np.stack([axis, axis + np.array([1e-9, -1e-9, 0.0])])  # on the axis, theta -> 0
    wide = np.array([np.sin(np.deg2rad(100)), 0.0, np.cos(np.deg2rad(100))])
    out = _compiled(model.name)(params, pts, pix, _bad_points(model), params_fd, points_fd,
                                axis_pts, wide)
    out = {k: jax.tree_util.tree_map(np.asarray, v) for k, v in out.items()}
    out.update(p_steps=p_steps, x_steps=x_steps, axis=axis)
    return model, params, pts, pix, out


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
        expected = [params[model.index("cx")], params[model.index("cy")]]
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
    off-axis (ray_kind "unit"); perspective models do not."""
    model, params, pts, pix, out = evaluated
    if model.name == "BAL":  # looks down -z: covered by the behind-camera test
        return
    assert bool(out["wide_valid"]) == (model.ray_kind == "unit")


def test_initial_params_have_the_right_length_and_centre():
    for model in MODELS:
        p = model.initial_params(WIDTH, HEIGHT, 400.0)
        assert p.shape == (model.num_params,)
        assert np.isfinite(p).all()
        for n in model.focal_names:
            assert p[model.index(n)] == 400.0
        for n in model.metadata_names:
            assert p[model.index(n)] in (WIDTH, HEIGHT)
