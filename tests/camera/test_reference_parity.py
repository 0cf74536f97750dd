"""Parity with the reference implementations, read from golden JSON (no cv2/pycolmap needed):
pycolmap.Camera img_from_cam / cam_from_img / cam_ray_from_img for every COLMAP model, and
cv2.projectPoints (5, 8, 14 coefficients), cv2.fisheye.projectPoints and their iterative
inverses. Projection: <= 1e-9 px; unprojection: <= 1e-7 px equivalent."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxcal.camera import cam_from_img, get_model, img_from_cam
from tests.camera._evaluate import REF, evaluate_model

OPENCV_REF = json.loads((Path(__file__).parents[1] / "reference" / "opencv_reference.json").read_text())
COLMAP_MODELS = sorted(REF["models"])


def test_reference_covers_all_18_colmap_models_with_colmap_parameter_order():
    assert len(COLMAP_MODELS) == 18
    for name in COLMAP_MODELS:
        info = [s.strip() for s in REF["models"][name]["params_info"].split(",")]
        assert list(get_model(name).param_names) == info, name


@pytest.mark.parametrize("name", COLMAP_MODELS)
def test_img_from_cam_matches_pycolmap_within_1e9_px(name):
    out = evaluate_model(name)[-1]
    n = out["n_ref"]
    ref = np.array(REF["models"][name]["pixels"])
    assert out["ref_valid"][:n].all()
    assert np.abs(out["ref_uv"][:n] - ref).max() <= 1e-9


@pytest.mark.parametrize("name", COLMAP_MODELS)
def test_cam_from_img_matches_pycolmap(name):
    """pycolmap's cam_from_img is x/z, y/z; for unit-ray models compare ray[:2] / ray[2], and
    the ray itself with cam_ray_from_img. Tolerance 1e-7 px times the focal length scale."""
    out, model = evaluate_model(name)[-1], get_model(name)
    n = out["n_ref"]
    entry = REF["models"][name]
    xy = out["ref_xy"][:n]
    if model.ray_kind == "unit":
        xy = xy[:, :2] / xy[:, 2:]
    f = max(entry["params"][0], 1.0)  # focal length (w for EQUIRECTANGULAR): px per unit
    assert np.abs(xy - np.array(entry["cam_from_img"])).max() * f <= 1e-7
    assert np.abs(out["ref_rays"][:n] - np.array(entry["cam_ray_from_img"])).max() <= 1e-9


def _params(case):
    K = np.array(case["K"])
    return np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.array(case["dist"])


@pytest.mark.parametrize("case", ["distcoeffs5", "distcoeffs8", "distcoeffs14"])
def test_opencv_full14_matches_cv2_project_points_with_5_8_and_14_coefficients(case):
    c = OPENCV_REF["cases"][case]
    fc, dist = _params(c)
    d14 = np.zeros(14)
    d14[: len(dist)] = dist
    params = np.r_[fc, d14]
    uv, valid = img_from_cam("OPENCV_FULL14", params, np.array(c["points_cam"]))
    assert np.asarray(valid).all()
    assert np.abs(np.asarray(uv) - np.array(c["pixels"])).max() <= 1e-9
    xy = np.asarray(cam_from_img("OPENCV_FULL14", params, np.array(c["pixels"])))
    assert np.abs(xy - np.array(c["undistorted_xy"])).max() * fc[0] <= 1e-7


def test_opencv_fisheye_is_cv2_fisheye_project_points():
    c = OPENCV_REF["cases"]["fisheye"]
    fc, dist = _params(c)
    params = np.r_[fc, dist]
    uv, valid = img_from_cam("OPENCV_FISHEYE", params, np.array(c["points_cam"]))
    assert np.asarray(valid).all()
    assert np.abs(np.asarray(uv) - np.array(c["pixels"])).max() <= 1e-9
    rays = np.asarray(cam_from_img("OPENCV_FISHEYE", params, np.array(c["pixels"])))
    xy = rays[:, :2] / rays[:, 2:]
    assert np.abs(xy - np.array(c["undistorted_xy"])).max() * fc[0] <= 1e-7


def test_reference_json_records_its_provenance():
    for doc, lib in ((REF, "pycolmap"), (OPENCV_REF, "opencv")):
        assert doc["script"].startswith("tests/reference/make_")
        assert doc["library"].startswith(lib) and doc["date"]
