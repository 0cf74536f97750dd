"""Exports of a self-calibrated camera (jaxcal.io.exports, calibration_dict_from_params), each
read back by an independent reader: cv2.FileStorage and cv2.projectPoints, xml.etree with
jaxcal's Metashape frame model, OpenSfM's brown formula and normalisation written out here, a
PLY parser built on np.frombuffer, and jaxcal's own calibration loader."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from jaxcal.camera import img_from_cam
from jaxcal.io.calibration import (apply_calibration, calibration_arrays,
                                   calibration_dict_from_params, load_calibration, write_calibration)
from jaxcal.io.exports import (metashape_xml_text_from_params, odm_cameras_json,
                               opencv_yaml_text_from_params, write_block_exports, write_ply)

W, H = 5472, 3648
# UAV-like cameras, COLMAP pixel origin (top-left pixel centre at (0.5, 0.5))
CAMERAS = {
    "OPENCV": np.array([3650.2, 3648.9, 2741.3, 1817.6, -0.12, 0.08, 3e-4, -6e-4]),
    "SIMPLE_RADIAL": np.array([3650.2, 2741.3, 1817.6, -0.07]),
    "RADIAL": np.array([3650.2, 2741.3, 1817.6, -0.07, 0.02]),
    "PINHOLE": np.array([3650.2, 3648.9, 2741.3, 1817.6]),
    "FULL_OPENCV": np.array([3650.2, 3648.9, 2741.3, 1817.6, -0.12, 0.08, 3e-4, -6e-4, 0.011,
                             0, 0, 0]),
    "BROWN": np.array([3648.9, 2741.3, 1817.6, -0.12, 0.08, 0.011, -6e-4, 3e-4, 1.3, 0.0]),
    "METASHAPE_FRAME": np.array([3648.9, 5.3, -6.4, 1.3, 0.0, -0.12, 0.08, 0.011, 0.0, -6e-4, 3e-4,
                                 W, H]),
}


def _rays(n=9, half_x=0.7, half_y=0.5):
    x, y = np.meshgrid(np.linspace(-half_x, half_x, n), np.linspace(-half_y, half_y, n))
    return np.stack([x.ravel(), y.ravel(), np.ones(n * n)], -1) * 7.0


def _project(model, params, X):
    uv, valid = img_from_cam(model, params, X)
    assert np.asarray(valid).all()
    return np.asarray(uv)


# ----------------------------------------------------------------------------- calibration.json


def test_calibration_json_round_trip_through_load_and_apply(tmp_path):
    from jaxcal.ba import BundleProblem

    p = CAMERAS["OPENCV"]
    sigma = np.array([0.8, 0.8, 0.5, 0.5, 1e-4, np.nan, 2e-5, 2e-5])  # k2 held
    A = np.random.default_rng(0).normal(size=(8, 8))
    cov = A @ A.T * 1e-6
    cov[5, :] = np.nan
    cov[:, 5] = np.nan
    d = calibration_dict_from_params("OPENCV", W, H, p, sigma=sigma, covariance=cov, rms_px=0.61,
                                     source="test block", notes=("a note",))
    assert d["pixel_origin"] == "opencv" and d["fixed"] == ["k2"] and d["notes"] == ["a note"]
    calib = load_calibration(write_calibration(tmp_path / "calibration.json", d))
    mean, cov_back, sig_back = calibration_arrays(calib)
    want = p.copy()
    want[2:4] -= 0.5  # COLMAP -> OpenCV pixel origin
    np.testing.assert_allclose(mean, want, rtol=0, atol=1e-12)
    keep = np.arange(8) != 5
    np.testing.assert_allclose(cov_back[np.ix_(keep, keep)], cov[np.ix_(keep, keep)], rtol=1e-15)
    assert np.all(cov_back[5] == 0) and np.all(cov_back[:, 5] == 0) and sig_back[5] == 0
    np.testing.assert_allclose(sig_back[keep], sigma[keep], rtol=1e-15)

    prob = BundleProblem(model="OPENCV", intrinsics=np.zeros((2, 8)), image_camera=np.array([0, 1]),
                         quat_wxyz=np.array([[1.0, 0, 0, 0]] * 2), translation=np.zeros((2, 3)),
                         points=np.array([[0, 0, 5.0]]), obs_pixels=np.array([[W / 2, H / 2]] * 2),
                         obs_image=np.array([0, 1]), obs_point=np.zeros(2, int),
                         camera_sizes=np.array([[W, H]] * 2), meta={"pixel_origin": "colmap"})
    fixed, refine = apply_calibration(prob, calib, "fixed")
    assert refine == ()
    np.testing.assert_allclose(fixed.intrinsics, np.tile(p, (2, 1)), rtol=0, atol=1e-12)
    prior, refine = apply_calibration(prob, calib, "prior")
    assert "k2" not in refine and len(refine) == 7
    np.testing.assert_allclose(prior.intrinsic_prior_mean[1], p, rtol=0, atol=1e-12)


def test_calibration_dict_takes_opencv_origin_and_rejects_bad_input():
    p = CAMERAS["SIMPLE_RADIAL"]
    d = calibration_dict_from_params("SIMPLE_RADIAL", W, H, p, pixel_origin="opencv")
    assert d["params"]["cx"] == p[1] and d["fixed"] == ["f", "cx", "cy", "k"]
    assert "covariance" not in d
    with pytest.raises(ValueError, match=r"pixel_origin='corner'"):
        calibration_dict_from_params("SIMPLE_RADIAL", W, H, p, pixel_origin="corner")
    with pytest.raises(ValueError, match=r"covariance=\.\.\.\) must be 4x4"):
        calibration_dict_from_params("SIMPLE_RADIAL", W, H, p, covariance=np.eye(3))
    with pytest.raises(ValueError, match="expects 4 parameters"):
        calibration_dict_from_params("SIMPLE_RADIAL", W, H, p[:3])


# ----------------------------------------------------------------------------- OpenCV YAML


def test_opencv_yaml_reads_back_with_cv2_file_storage(tmp_path):
    import cv2

    p = CAMERAS["OPENCV"]
    f = tmp_path / "opencv.yaml"
    f.write_text(opencv_yaml_text_from_params("OPENCV", W, H, p, rms_px=0.5))
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat().ravel()
    assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == (W, H)
    assert fs.getNode("pixel_origin").string() == "opencv"
    fs.release()
    np.testing.assert_array_equal(K, [[p[0], 0, p[2] - 0.5], [0, p[1], p[3] - 0.5], [0, 0, 1]])
    np.testing.assert_array_equal(dist, [p[4], p[5], p[6], p[7], 0.0])


@pytest.mark.parametrize("model", ["BROWN", "METASHAPE_FRAME", "FULL_OPENCV", "SIMPLE_RADIAL"])
def test_opencv_yaml_projects_like_jaxcal_with_cv2(tmp_path, model):
    import cv2

    f = tmp_path / "opencv.yaml"
    f.write_text(opencv_yaml_text_from_params(model, W, H, CAMERAS[model]))
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    X = _rays()
    uv_cv, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, dist)
    np.testing.assert_allclose(uv_cv.reshape(-1, 2) + 0.5, _project(model, CAMERAS[model], X),
                               rtol=0, atol=1e-8)


def test_opencv_yaml_takes_fisheye_and_refuses_what_has_no_equivalent():
    text = opencv_yaml_text_from_params("OPENCV_FISHEYE", W, H, [1800.0, 1800.0, 2736, 1824, 0.01,
                                                                 -0.002, 0, 0])
    assert "fisheye" in text
    with pytest.raises(ValueError, match=r"opencv_yaml_text_from_params: camera model 'FOV'.*supported: "):
        opencv_yaml_text_from_params("FOV", W, H, [1800.0, 1800.0, 2736, 1824, 0.9])


# ----------------------------------------------------------------------------- Metashape XML


def _metashape_params(xml_text):
    g = {c.tag: c.text for c in ET.fromstring(xml_text)}
    val = lambda k: float(g.get(k, 0.0))  # noqa: E731
    assert g["projection"] == "frame"
    return np.array([val("f"), val("cx"), val("cy"), val("b1"), val("b2"), val("k1"), val("k2"),
                     val("k3"), val("k4"), val("p1"), val("p2"), int(g["width"]), int(g["height"])])


@pytest.mark.parametrize("model", ["OPENCV", "FULL_OPENCV", "SIMPLE_RADIAL", "BROWN", "METASHAPE_FRAME"])
def test_metashape_xml_projects_like_the_source_model(model):
    ms = _metashape_params(metashape_xml_text_from_params(model, W, H, CAMERAS[model]))
    X = _rays()
    np.testing.assert_allclose(_project("METASHAPE_FRAME", ms, X), _project(model, CAMERAS[model], X),
                               rtol=0, atol=1e-9)


def test_metashape_xml_keeps_skew_and_swaps_p_against_opencv():
    brown = CAMERAS["BROWN"].copy()
    brown[9] = -2.1  # B2 skew: Metashape's b2
    text = metashape_xml_text_from_params("BROWN", W, H, brown, date="2024-01-01")
    ms = _metashape_params(text)
    assert ms[4] == -2.1 and "<date>2024-01-01</date>" in text
    X = _rays()
    np.testing.assert_allclose(_project("METASHAPE_FRAME", ms, X), _project("BROWN", brown, X),
                               rtol=0, atol=1e-9)
    ms_cv = _metashape_params(metashape_xml_text_from_params("OPENCV", W, H, CAMERAS["OPENCV"]))
    assert (ms_cv[9], ms_cv[10]) == (CAMERAS["OPENCV"][7], CAMERAS["OPENCV"][6])  # P1 = p2


# ----------------------------------------------------------------------------- OpenDroneMap


def _opensfm_brown_pixels(cam, X):
    """OpenSfM's brown camera (doc/source/geometry.rst) in normalized image coordinates, then
    OpenSfM's denormalized_image_coordinates (pixel = n * max(w, h) - 0.5 + w / 2, OpenCV's
    pixel origin)."""
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    r2 = x * x + y * y
    dr = 1 + cam["k1"] * r2 + cam["k2"] * r2**2 + cam["k3"] * r2**3
    xd = x * dr + 2 * cam["p1"] * x * y + cam["p2"] * (r2 + 2 * x * x)
    yd = y * dr + 2 * cam["p2"] * x * y + cam["p1"] * (r2 + 2 * y * y)
    nx, ny = cam["focal_x"] * xd + cam["c_x"], cam["focal_y"] * yd + cam["c_y"]
    w, h = cam["width"], cam["height"]
    s = max(w, h)
    return np.stack([nx * s - 0.5 + w / 2, ny * s - 0.5 + h / 2], -1)


@pytest.mark.parametrize("model", ["OPENCV", "SIMPLE_RADIAL", "RADIAL", "PINHOLE", "FULL_OPENCV",
                                   "BROWN", "METASHAPE_FRAME"])
def test_odm_cameras_json_projects_like_jaxcal_with_opensfm_brown(model):
    doc = odm_cameras_json(model, W, H, CAMERAS[model], make="DJI", camera_model_name="FC6310R")
    (key, cam), = doc.items()
    assert key.startswith(f"v2 dji fc6310r {W} {H} brown 0.66")
    assert cam["projection_type"] == "brown" and (cam["width"], cam["height"]) == (W, H)
    json.dumps(doc, allow_nan=False)
    X = _rays()
    np.testing.assert_allclose(_opensfm_brown_pixels(cam, X) + 0.5, _project(model, CAMERAS[model], X),
                               rtol=0, atol=1e-8)


def test_odm_normalises_by_the_larger_side_around_the_image_centre():
    w, h = 3000, 4000  # portrait: the height is the larger side
    p = np.array([3000.0, 3010.0, 1500.0, 2000.0, -0.1, 0.02, 1e-4, 2e-4])  # centred (COLMAP)
    (_, cam), = odm_cameras_json("OPENCV", w, h, p).items()
    assert cam["focal_x"] == 0.75 and cam["focal_y"] == 3010.0 / 4000
    assert cam["c_x"] == 0.0 and cam["c_y"] == 0.0
    (_, cam2), = odm_cameras_json("OPENCV", w, h, p - [0, 0, 0.5, 0.5, 0, 0, 0, 0],
                                  pixel_origin="opencv").items()
    assert cam2 == cam
    X = _rays()
    np.testing.assert_allclose(_opensfm_brown_pixels(cam, X) + 0.5, _project("OPENCV", p, X), atol=1e-8)


@pytest.mark.parametrize("model,params", [
    ("OPENCV_FISHEYE", [1800.0, 1800.0, 2736, 1824, 0.01, -0.002, 0, 0]),
    ("FULL_OPENCV", [3650.2, 3648.9, 2741.3, 1817.6, -0.12, 0.08, 3e-4, -6e-4, 0.011, 0.01, 0, 0]),
    ("BROWN", [3648.9, 2741.3, 1817.6, -0.12, 0.08, 0.011, -6e-4, 3e-4, 1.3, 0.5]),
])
def test_odm_refuses_models_without_a_brown_equivalent_in_one_line(model, params):
    with pytest.raises(ValueError, match=rf"odm_cameras_json: camera model '{model}'.*cameras.json") as e:
        odm_cameras_json(model, W, H, params)
    assert "\n" not in str(e.value)


# ----------------------------------------------------------------------------- PLY


def _read_ply(path):
    """Independent reader: ASCII header up to end_header, then the binary body as a structured
    array whose dtype comes from the header's property lines."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    types = {"double": "<f8", "uchar": "u1", "float": "<f4"}
    n, props, comments = None, [], []
    for line in header[2:-1]:
        word, *rest = line.split(" ")
        if word == "comment":
            comments.append(" ".join(rest))
        elif word == "element":
            assert rest[0] == "vertex"
            n = int(rest[1])
        elif word == "property":
            props.append((rest[1], types[rest[0]]))
    body = np.frombuffer(raw[end:], dtype=np.dtype(props))
    assert len(body) == n
    return body, comments


def test_ply_with_and_without_colours_reads_back(tmp_path):
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(50, 3)) * 100 + [441000.0, 4564000.0, 350.0]  # UTM-sized
    rgb = rng.integers(0, 256, size=(50, 3))
    body, comments = _read_ply(write_ply(tmp_path / "c.ply", xyz, rgb, comments=("EPSG:32617", "x")))
    assert comments == ["EPSG:32617", "x"]
    assert body.dtype.names == ("x", "y", "z", "red", "green", "blue")
    np.testing.assert_array_equal(np.stack([body["x"], body["y"], body["z"]], 1), xyz)
    np.testing.assert_array_equal(np.stack([body["red"], body["green"], body["blue"]], 1), rgb)
    body, _ = _read_ply(write_ply(tmp_path / "p.ply", xyz))
    assert body.dtype.names == ("x", "y", "z")
    np.testing.assert_array_equal(body["z"], xyz[:, 2])
    with pytest.raises(ValueError, match=r"write_ply\(xyz=\.\.\.\)"):
        write_ply(tmp_path / "bad.ply", xyz[:, :2])
    with pytest.raises(ValueError, match=r"write_ply\(rgb=\.\.\.\)"):
        write_ply(tmp_path / "bad.ply", xyz, rgb + 300)
    with pytest.raises(ValueError, match="one line"):
        write_ply(tmp_path / "bad.ply", xyz, comments=("a\nb",))


# ----------------------------------------------------------------------------- block exports


def test_block_exports_write_every_format(tmp_path):
    p = CAMERAS["OPENCV"]
    xyz = np.random.default_rng(2).normal(size=(20, 3))
    files = write_block_exports(tmp_path, model="OPENCV", width=W, height=H, params=p,
                                sigma=np.full(8, 1e-3), rms_px=0.7, points_xyz=xyz,
                                points_rgb=np.full((20, 3), 200), make="DJI", camera_model_name="FC6310R")
    assert set(files) == {"calibration.json", "opencv.yaml", "metashape_calibration.xml",
                          "cameras.json", "points.ply"}
    assert all(f.parent == tmp_path / "exports" and f.stat().st_size > 0 for f in files.values())
    calib = load_calibration(files["calibration.json"])
    assert calib["rms_px"] == 0.7 and calib["notes"] == []
    np.testing.assert_allclose(calibration_arrays(calib)[0][2:4], p[2:4] - 0.5, atol=1e-12)
    (_, cam), = json.loads(files["cameras.json"].read_text()).items()
    assert cam["focal_x"] == pytest.approx(p[0] / W)
    body, _ = _read_ply(files["points.ply"])
    np.testing.assert_array_equal(body["x"], xyz[:, 0])
    assert not list((tmp_path / "exports").glob(".*tmp"))  # atomic writes leave no temp files


def test_block_exports_skip_a_format_the_model_cannot_hold_and_say_so(tmp_path):
    fisheye = [1800.0, 1800.0, 2736, 1824, 0.01, -0.002, 0.0, 0.0]
    files = write_block_exports(tmp_path, model="OPENCV_FISHEYE", width=W, height=H, params=fisheye)
    assert set(files) == {"calibration.json", "opencv.yaml", "metashape_calibration.xml"}
    notes = load_calibration(files["calibration.json"])["notes"]
    assert len(notes) == 1 and notes[0].startswith("cameras.json not written: odm_cameras_json")
