"""A few live cross-checks against the installed cv2 and pycolmap on fresh random inputs
(the golden-JSON tests cover every model without either library)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.camera import cam_ray_from_img, img_from_cam
from tests.helpers import points_in_view, typical_params


@pytest.mark.opencv
def test_live_cv2_project_points_with_random_14_coefficients_and_a_pose():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(11)
    params = typical_params("OPENCV_FULL14") * rng.uniform(0.8, 1.2, 18)
    K = np.array([[params[0], 0, params[2]], [0, params[1], params[3]], [0, 0, 1.0]])
    rvec, tvec = rng.normal(0, 0.1, 3), rng.normal(0, 0.2, 3)
    X_cam = points_in_view(rng, 64, 35.0, (1.0, 5.0))
    R, _ = cv2.Rodrigues(rvec)
    X_world = (X_cam - tvec) @ R  # world points that the pose maps onto X_cam
    ref, _ = cv2.projectPoints(X_world, rvec, tvec, K, params[4:])
    uv, valid = img_from_cam("OPENCV_FULL14", params, X_cam)
    assert np.asarray(valid).all()
    assert np.abs(np.asarray(uv) - ref[:, 0]).max() <= 1e-9


@pytest.mark.opencv
def test_live_cv2_fisheye_project_points_is_colmap_opencv_fisheye():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(12)
    params = typical_params("OPENCV_FISHEYE") * rng.uniform(0.8, 1.2, 8)
    K = np.array([[params[0], 0, params[2]], [0, params[1], params[3]], [0, 0, 1.0]])
    X = points_in_view(rng, 64, 88.0)
    ref, _ = cv2.fisheye.projectPoints(X[None], np.zeros(3), np.zeros(3), K, params[4:])
    uv, _ = img_from_cam("OPENCV_FISHEYE", params, X)
    assert np.abs(np.asarray(uv) - ref[0]).max() <= 1e-9


@pytest.mark.colmap
@pytest.mark.parametrize("name", ["OPENCV", "RAD_TAN_THIN_PRISM_FISHEYE", "EUCM"])
def test_live_pycolmap_projection_and_rays_with_perturbed_params(name):
    pycolmap = pytest.importorskip("pycolmap")
    rng = np.random.default_rng(13)
    params = typical_params(name) * rng.uniform(0.9, 1.1, typical_params(name).size)
    cam = pycolmap.Camera(model=name, width=640, height=480, params=params)
    X = points_in_view(rng, 32, 80.0 if "FISHEYE" in name or name == "EUCM" else 30.0)
    uv, valid = img_from_cam(name, params, X)
    assert np.asarray(valid).all()
    assert np.abs(np.asarray(uv) - cam.img_from_cam(X)).max() <= 1e-9
    rays, rvalid = cam_ray_from_img(name, params, np.asarray(uv))
    assert np.asarray(rvalid).all()
    assert np.abs(np.asarray(rays) - cam.cam_ray_from_img(np.asarray(uv))).max() <= 1e-9
