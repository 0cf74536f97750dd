"""Shared, cached evaluation of every registered model for the camera tests.

One jitted call per model computes all that the contract and reference tests compare, so each
model compiles its building blocks once per test session (the suite must stay fast on 2 cores).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.camera import cam_from_img, cam_ray_from_img, get_model, img_from_cam
from tests.helpers import HEIGHT, WIDTH, image_grid, typical_params


def _points(model):
    """In-domain points at depths 0.5, 1 and 2 (BAL: in front is -z)."""
    rng = np.random.default_rng(7)
    wide = model.beyond_hemisphere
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


FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
FD_POINTS = (0, 7, 15)
FD_STEP = 1e-7


def _bad_points(model):
    """Points outside the model's domain (behind the camera, zero, non-finite)."""
    if model.name == "BAL":
        bad = [[0.1, 0.2, 1.0], [0.0, 0.0, 0.0]]
    elif model.name == "EQUIRECTANGULAR":
        bad = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # the whole sphere is its domain; only 0 is not
    elif model.beyond_hemisphere:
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

    def f(params, points, pixels, bad, params_fd, points_fd, axis_pts, wide_pt, ref_pts, ref_pix):
        # Few, large calls: one compile of each building block keeps the suite fast.
        n, n_fd, n_bad = len(points), points_fd.shape[0] * points_fd.shape[1], len(bad)
        all_pts = jnp.concatenate([points, 0.3 * points, 7.0 * points,
                                   points_fd.reshape(-1, 3), bad, axis_pts, wide_pt[None],
                                   ref_pts])
        uv_all, valid_all = img_from_cam(model, params, all_pts)
        out = {"uv": uv_all[:n], "valid": valid_all[:n],
               "uv_scaled": jnp.stack([uv_all[n:2 * n], uv_all[2 * n:3 * n]])}
        k = 3 * n
        out["uv_points_fd"] = uv_all[k:k + n_fd].reshape(points_fd.shape[:2] + (2,))
        k += n_fd
        out["bad_uv"], out["bad_valid"] = uv_all[k:k + n_bad], valid_all[k:k + n_bad]
        k += n_bad
        out["axis_uv"], out["axis_valid"] = uv_all[k], valid_all[k]
        k += 2
        out["wide_valid"] = valid_all[k]
        out["ref_uv"], out["ref_valid"] = uv_all[k + 1:], valid_all[k + 1:]
        n_pix = len(pixels)
        pix_all = jnp.concatenate([out["uv"], pixels, ref_pix])
        xy_all = cam_from_img(model, params, pix_all)
        out["xy"], out["ref_xy"] = xy_all[:n], xy_all[n + n_pix:]
        rays, rvalid = cam_ray_from_img(model, params, pix_all)
        out["rays_pts"], out["rays_pts_valid"] = rays[:n], rvalid[:n]
        out["rays"], out["rays_valid"] = rays[n:n + n_pix], rvalid[n:n + n_pix]
        out["ref_rays"] = rays[n + n_pix:]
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


REF = json.loads((Path(__file__).parents[1] / "reference" / "colmap_reference.json").read_text())
N_REF = 16


def _ref_inputs(name):
    """pycolmap reference points / pixels for COLMAP models, padded to N_REF (one shape)."""
    entry = REF["models"].get(name)
    if entry is None:
        return np.tile([[0.0, 0.0, 1.0]], (N_REF, 1)), np.zeros((N_REF, 2)), 0
    pts, pix = np.array(entry["points_cam"]), np.array(entry["pixels"])
    n = len(pts)
    idx = np.arange(N_REF) % n
    return pts[idx], pix[idx], n


@functools.lru_cache(maxsize=None)
def evaluate_model(name):
    """Everything the camera tests check for one model, from one compiled call (cached)."""
    model = get_model(name)
    params = typical_params(model)
    pts, pix = _points(model), _pixels(model)
    params_fd, p_steps = _perturbations(params, FD_STEP)
    params_fd = np.broadcast_to(params_fd, (len(FD_POINTS),) + params_fd.shape)
    pfd = [_perturbations(pts[i], FD_STEP) for i in FD_POINTS]
    points_fd, x_steps = np.stack([q[0] for q in pfd]), np.stack([q[1] for q in pfd])
    axis = np.array([0.0, 0.0, -1.0 if model.name == "BAL" else 1.0])
    axis_pts = np.stack([axis, axis + np.array([1e-9, -1e-9, 0.0])])  # on the axis, theta -> 0
    wide = np.array([np.sin(np.deg2rad(100)), 0.0, np.cos(np.deg2rad(100))])
    ref_pts, ref_pix, n_ref = _ref_inputs(name)
    args = (params, pts, pix, _bad_points(model), params_fd, points_fd, axis_pts, wide,
            ref_pts, ref_pix)
    # Tiny inputs: LLVM -O0 compiles ~30 % faster and the run time does not matter here.
    out = _compiled(model.name).lower(*args).compile(compiler_options=FAST_COMPILE)(*args)
    out = {k: jax.tree_util.tree_map(np.asarray, v) for k, v in out.items()}
    out.update(p_steps=p_steps, x_steps=x_steps, axis=axis, n_ref=n_ref)
    return model, params, pts, pix, out
