"""MEI against cv2.omnidir (golden values: tests/reference/make_omnidir_reference.py, run in its
own venv because cv2.omnidir needs the contrib build), OCAM against the OCamCalib toolbox's own
formulas (cam2world, world2cam with the polynomial's roots, world2cam_fast) written out here in
the toolbox's frame. Jacobians, batching and the optical axis of both are in the contract test."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from jaxcal.camera import cam_ray_from_img, get_model, img_from_cam
from jaxcal.camera.ocam import (from_ocamcalib, image_circle_radius, ocamcalib_invpol,
                                to_ocamcalib)

REF = json.loads((Path(__file__).parents[1] / "reference" / "omnidir_reference.json").read_text())

# A 190-degree-and-wider fisheye on a 1280 x 960 sensor: the 190-degree circle has a radius of
# ~505 px, the polynomial stays one-to-one well beyond it.
OCAM_WIDE = np.array([300.0, 645.3, 478.6, -0.33, 0.03, -0.045, 1.0009, 4e-4, -3e-4])


def test_mei_parameters_are_opencv_omnidir_order():
    assert get_model("MEI").param_names == ("xi", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")


@pytest.mark.parametrize("k", range(len(REF["projections"])),
                         ids=[f"xi={p['params'][0]}" for p in REF["projections"]])
def test_mei_projection_matches_cv2_omnidir_project_points(k):
    entry = REF["projections"][k]
    pts, expected = np.array(entry["points_cam"]), np.array(entry["pixels"])
    uv, valid = img_from_cam("MEI", np.array(entry["params"]), pts)
    assert np.asarray(valid).all()
    assert np.abs(np.asarray(uv) - expected).max() <= 1e-9


@pytest.mark.parametrize("k", range(len(REF["projections"])),
                         ids=[f"xi={p['params'][0]}" for p in REF["projections"]])
def test_mei_rays_of_cv2_pixels_are_the_points_directions(k):
    entry = REF["projections"][k]
    pts, pix = np.array(entry["points_cam"]), np.array(entry["pixels"])
    rays, valid = cam_ray_from_img("MEI", np.array(entry["params"]), pix)
    assert np.asarray(valid).all()
    unit = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(rays), unit, atol=1e-9)


@pytest.mark.parametrize("xi", [0.3, 1.0, 1.8, 3.0])
def test_mei_points_past_the_fold_are_invalid_with_finite_pixels(xi):
    w = xi if xi <= 1 else 1 / xi
    params = np.array([xi, 500.0, 500.0, 640.0, 480.0, -0.1, 0.01, 0.0, 0.0])
    zs = np.array([-w + 1e-3, max(-w - 1e-3, -1.0), -1.0])
    pts = np.stack([np.sqrt(1 - zs**2), np.zeros(3), zs], 1)
    uv, valid = img_from_cam("MEI", params, pts)
    assert np.asarray(valid).tolist() == [True, False, False]
    assert np.isfinite(np.asarray(uv)).all()


# ----------------------------------------------------------------------------- OCAM


def _toolbox(params):
    t = to_ocamcalib(params, one_based=False)
    return np.array(t["pol"]), t["xc"], t["yc"], t["c"], t["d"], t["e"]


def _cam2world(params, pixels):
    """OCamCalib's cam2world (ocam_functions.c), in its frame: point2D = (row, column), rays
    (x along rows, y along columns, z = pol(rho)), then mapped to jaxcal's (y, x, -z)."""
    pol, xc, yc, c, d, e = _toolbox(params)
    row, col = pixels[:, 1], pixels[:, 0]
    invdet = 1 / (c - d * e)
    xp = invdet * ((row - xc) - d * (col - yc))
    yp = invdet * (-e * (row - xc) + c * (col - yc))
    rho = np.hypot(xp, yp)
    zp = np.polynomial.polynomial.polyval(rho, pol)
    ray = np.stack([yp, xp, -zp], 1)  # jaxcal frame
    return ray / np.linalg.norm(ray, axis=1, keepdims=True)


def _world2cam(params, points):
    """OCamCalib's world2cam (Matlab): rho = the smallest positive real root of
    pol(rho) - tan(theta) rho, theta = atan(z / |(x, y)|) in the toolbox's frame."""
    pol, xc, yc, c, d, e = _toolbox(params)
    out = []
    for X, Y, Z in points:
        xo, yo, zo = Y, X, -Z
        norm = math.hypot(xo, yo)
        m = zo / norm
        coeffs = pol.copy()
        coeffs[1] -= m
        roots = np.polynomial.polynomial.polyroots(coeffs)
        real = roots[(np.abs(roots.imag) < 1e-9) & (roots.real > 0)].real
        rho = real.min()
        x, y = xo / norm * rho, yo / norm * rho
        out.append([x * e + y + yc, x * c + y * d + xc])  # (column, row) = (u, v)
    return np.array(out)


def _directions(max_theta_deg, n_theta=12, n_phi=16):
    t = np.radians(np.linspace(0.5, max_theta_deg, n_theta))
    p = np.radians(np.arange(n_phi) * 360 / n_phi + 3.0)
    t, p = np.meshgrid(t, p, indexing="ij")
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)


def test_ocam_back_projection_is_ocamcalib_cam2world():
    rng = np.random.default_rng(1)
    pix = rng.uniform([0, 0], [1280, 960], (200, 2))
    rays, valid = cam_ray_from_img("OCAM", OCAM_WIDE, pix)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(rays), _cam2world(OCAM_WIDE, pix), atol=1e-13)


def test_ocam_projection_is_ocamcalib_world2cam_beyond_90_degrees():
    pts = _directions(97.0) * np.repeat([0.5, 3.0], 96)[:, None]
    uv, valid = img_from_cam("OCAM", OCAM_WIDE, pts)
    assert np.asarray(valid).all()
    np.testing.assert_allclose(np.asarray(uv), _world2cam(OCAM_WIDE, pts), atol=1e-8)


def test_ocam_round_trip_pixel_ray_pixel_over_a_190_degree_image_circle():
    radius = image_circle_radius(OCAM_WIDE, 190.0)
    assert radius > 400
    # a polar grid out to the 190-degree circle, on the sensor plane, then through the affine
    r = np.linspace(0.0, radius, 40)
    a = np.radians(np.arange(0, 360, 7.5))
    r, a = np.meshgrid(r, a, indexing="ij")
    f, cx, cy, c, d, e = OCAM_WIDE[[0, 1, 2, 6, 7, 8]]
    xn, yn = (r * np.cos(a)).ravel() / f, (r * np.sin(a)).ravel() / f
    pix = np.stack([f * (xn + e * yn) + cx, f * (d * xn + c * yn) + cy], 1)
    rays, valid = cam_ray_from_img("OCAM", OCAM_WIDE, pix)
    theta = np.degrees(np.arccos(np.clip(np.asarray(rays)[:, 2], -1, 1)))
    assert np.asarray(valid).all() and theta.max() == pytest.approx(95.0, abs=1e-6)
    back, bvalid = img_from_cam("OCAM", OCAM_WIDE, rays)
    assert np.asarray(bvalid).all()
    assert np.abs(np.asarray(back) - pix).max() <= 1e-7


def test_ocam_rays_behind_the_fold_or_straight_back_are_invalid_with_finite_pixels():
    params = OCAM_WIDE.copy()
    params[5] = -0.01  # k4: w(r) - r w'(r) > 0 everywhere; the model reaches ~180 degrees
    pts = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [1e-3, 0.0, -1.0]])
    uv, valid = img_from_cam("OCAM", params, pts)
    assert not np.asarray(valid)[:2].any()
    assert np.isfinite(np.asarray(uv)).all()
    folding = OCAM_WIDE.copy()
    folding[5] = 0.2  # w turns up again: the angle peaks, rays past the peak do not project
    uv, valid = img_from_cam("OCAM", folding, np.array([[math.sin(2.5), 0.0, math.cos(2.5)]]))
    assert not bool(np.asarray(valid)[0]) and np.isfinite(np.asarray(uv)).all()


def test_ocamcalib_conversion_is_exact_both_ways_and_one_based():
    t = to_ocamcalib(OCAM_WIDE)
    assert t["pol"][0] == -OCAM_WIDE[0] and t["pol"][1] == 0.0
    assert (t["xc"], t["yc"]) == (OCAM_WIDE[2] + 1, OCAM_WIDE[1] + 1)  # row, column; Matlab origin
    back = from_ocamcalib(t["pol"], t["xc"], t["yc"], t["c"], t["d"], t["e"])
    np.testing.assert_allclose(back, OCAM_WIDE, rtol=1e-15, atol=1e-15)
    with pytest.raises(ValueError, match="a1 = 0"):
        from_ocamcalib([-300.0, 0.1, 1e-3], 1.0, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="degree-4"):
        from_ocamcalib([-300.0, 0.0, 1e-3, 0.0, 0.0, 1e-14], 1.0, 1.0, 1.0, 0.0, 0.0)


def test_ocamcalib_invpol_reproduces_the_exact_projection_as_world2cam_fast():
    radius = image_circle_radius(OCAM_WIDE, 190.0)
    invpol, err = ocamcalib_invpol(OCAM_WIDE, radius)
    assert err < 1e-3
    pts = _directions(95.0)
    pol, xc, yc, c, d, e = _toolbox(OCAM_WIDE)
    xo, yo, zo = pts[:, 1], pts[:, 0], -pts[:, 2]
    norm = np.hypot(xo, yo)
    rho = np.polynomial.polynomial.polyval(np.arctan(zo / norm), invpol)  # world2cam_fast
    x, y = xo / norm * rho, yo / norm * rho
    fast = np.stack([x * e + y + yc, x * c + y * d + xc], 1)
    uv, _ = img_from_cam("OCAM", OCAM_WIDE, pts)
    assert np.abs(fast - np.asarray(uv)).max() < 2e-3
