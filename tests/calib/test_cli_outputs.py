"""`jaxcal calibrate` end to end on the OpenCV samples (plus one image without a board), and
each written format read back by an independent reader: cv2.FileStorage, pycolmap, a numpy
implementation of Metashape's frame model, and `jaxcal adjust`'s calibration loader."""

import json
import shutil

import numpy as np
import pytest

pytestmark = pytest.mark.opencv


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory, sample_paths):
    import cv2

    from jaxcal.cli import main

    tmp = tmp_path_factory.mktemp("calib")
    imgs = tmp / "images"
    imgs.mkdir()
    for p in sample_paths:
        shutil.copy(p, imgs / p.name)
    cv2.imwrite(str(imgs / "blank.png"), np.full((480, 640), 128, np.uint8))
    out = tmp / "out"
    paths = sorted(str(p) for p in imgs.iterdir())
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["calibrate", *paths, "--pattern", "chessboard", "--inner-corners", "9x6",
                   "--square", "0.025", "--model", "OPENCV", "--sensor-size", "3.2x2.4", "--scale-to", "320x240",
                   "--out", str(out)])
    return rc, out, buf.getvalue(), paths


def test_contract_keys_are_written(cli_run):
    rc, out, _, _ = cli_run
    assert rc == 0
    d = json.loads((out / "calibration.json").read_text())
    assert d["model"] == "OPENCV" and (d["width"], d["height"]) == (640, 480)
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]
    assert list(d["params"]) == names and list(d["sigma"]) == names
    assert d["param_names"] == names and np.shape(d["covariance"]) == (8, 8)
    assert d["pixel_origin"] == "opencv"
    assert 0.3 < d["rms_px"] < 0.5
    assert len(d["per_image"]) == 14
    assert all({"image", "rms_px", "used"} <= set(p) for p in d["per_image"])
    np.testing.assert_allclose(np.sqrt(np.diag(d["covariance"])), [d["sigma"][n] for n in names])


def test_images_without_the_pattern_are_listed_and_skipped(cli_run):
    _, out, stdout, _ = cli_run
    assert "blank.png: pattern not found, skipped" in stdout
    d = json.loads((out / "calibration.json").read_text())
    blank = [p for p in d["per_image"] if p["image"] == "blank.png"][0]
    assert blank["used"] is False and blank["rms_px"] is None
    assert sum(p["used"] for p in d["per_image"]) == 13


def test_output_directory_holds_images_plots_and_report(cli_run):
    _, out, _, _ = cli_run
    for sub in ("Corners", "Poses", "Undistorted"):
        assert len(list((out / sub).glob("*.png"))) >= 13
    for f in ("allcorners.png", "error_histogram.png", "distortion.png", "residuals.png",
              "per_image_rms.png", "report.md", "calibration_opencv.yml", "camera_info.yaml",
              "colmap_cameras.txt", "calibration_metashape.xml"):
        assert (out / f).stat().st_size > 0, f
    assert "left02.jpg" in (out / "report.md").read_text()


def test_focal_in_mm_follows_the_sensor_size(cli_run):
    _, out, _, _ = cli_run
    d = json.loads((out / "calibration.json").read_text())
    assert d["focal_mm"]["fx"] == pytest.approx(d["params"]["fx"] * 3.2 / 640)


def test_opencv_yaml_reads_back_with_cv2_file_storage(cli_run):
    import cv2

    _, out, _, _ = cli_run
    d = json.loads((out / "calibration.json").read_text())
    fs = cv2.FileStorage(str(out / "calibration_opencv.yml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat().ravel()
    p = d["params"]
    np.testing.assert_allclose(K, [[p["fx"], 0, p["cx"]], [0, p["fy"], p["cy"]], [0, 0, 1]], rtol=1e-15)
    np.testing.assert_allclose(dist, [p["k1"], p["k2"], p["p1"], p["p2"], 0.0], rtol=1e-15)
    assert int(fs.getNode("image_width").real()) == 640


def test_ros_camera_info_holds_k_and_plumb_bob(cli_run):
    _, out, _, _ = cli_run
    text = (out / "camera_info.yaml").read_text()
    d = json.loads((out / "calibration.json").read_text())
    assert "distortion_model: plumb_bob" in text
    k_line = text.split("camera_matrix:")[1].split("data: [")[1].split("]")[0]
    K = np.array([float(x) for x in k_line.split(",")])
    assert K[0] == pytest.approx(d["params"]["fx"], rel=1e-11) and K[5] == pytest.approx(d["params"]["cy"], rel=1e-11)


def test_colmap_camera_line_projects_like_jaxcal_shifted_by_half_a_pixel(cli_run):
    pycolmap = pytest.importorskip("pycolmap")
    import cv2

    _, out, _, _ = cli_run
    line = [s for s in (out / "colmap_cameras.txt").read_text().splitlines() if not s.startswith("#")][0]
    cid, model, w, h, *params = line.split()
    cam = pycolmap.Camera(model=model, width=int(w), height=int(h), params=[float(x) for x in params])
    d = json.loads((out / "calibration.json").read_text())
    p = d["params"]
    K = np.array([[p["fx"], 0, p["cx"]], [0, p["fy"], p["cy"]], [0, 0, 1.0]])
    dist = np.array([p["k1"], p["k2"], p["p1"], p["p2"]])
    X = np.array([[0.1, -0.2, 1.0], [-0.3, 0.25, 1.2], [0.0, 0.0, 2.0]])
    uv_cv, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, dist)
    uv_colmap = np.array([cam.img_from_cam(x) for x in X])
    np.testing.assert_allclose(uv_colmap, uv_cv.reshape(-1, 2) + 0.5, atol=1e-9)


def test_metashape_xml_with_its_own_formula_projects_like_cv2(cli_run):
    import xml.etree.ElementTree as ET

    import cv2

    _, out, _, _ = cli_run
    root = ET.parse(out / "calibration_metashape.xml").getroot()
    g = {c.tag: c.text for c in root}
    f, cx, cy, b1 = (float(g[k]) for k in ("f", "cx", "cy", "b1"))
    K1, K2, P1, P2 = (float(g[k]) for k in ("k1", "k2", "p1", "p2"))
    w, h = int(g["width"]), int(g["height"])
    X = np.array([[0.1, -0.2, 1.0], [-0.3, 0.25, 1.2], [0.2, 0.15, 0.9]])
    # Metashape manual, frame cameras: P1 multiplies (r^2 + 2x^2), P2 multiplies 2xy in x'
    x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    r2 = x * x + y * y
    rad = 1 + K1 * r2 + K2 * r2 * r2
    xd = x * rad + P1 * (r2 + 2 * x * x) + 2 * P2 * x * y
    yd = y * rad + P2 * (r2 + 2 * y * y) + 2 * P1 * x * y
    u = w * 0.5 + cx + xd * f + xd * b1
    v = h * 0.5 + cy + yd * f
    d = json.loads((out / "calibration.json").read_text())
    p = d["params"]
    K = np.array([[p["fx"], 0, p["cx"]], [0, p["fy"], p["cy"]], [0, 0, 1.0]])
    uv_cv, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K,
                                 np.array([p["k1"], p["k2"], p["p1"], p["p2"]]))
    # Metashape's pixel origin is the image corner: OpenCV's + 0.5 px
    np.testing.assert_allclose(np.stack([u, v], 1), uv_cv.reshape(-1, 2) + 0.5, atol=1e-9)


def test_calibration_json_loads_into_jaxcal_adjust(cli_run):
    from jaxcal.io.calibration import apply_calibration, calibration_arrays, load_calibration
    from jaxcal.ba import BundleProblem

    _, out, _, _ = cli_run
    calib = load_calibration(out / "calibration.json")
    mean, cov, sigma = calibration_arrays(calib)
    d = json.loads((out / "calibration.json").read_text())
    np.testing.assert_array_equal(mean, list(d["params"].values()))
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), sigma)
    prob = BundleProblem(model="OPENCV", intrinsics=np.zeros((1, 8)), image_camera=np.zeros(1, int),
                         quat_wxyz=np.array([[1.0, 0, 0, 0]]), translation=np.zeros((1, 3)),
                         points=np.array([[0, 0, 5.0]]), obs_pixels=np.array([[320.0, 240.0]]),
                         obs_image=np.zeros(1, int), obs_point=np.zeros(1, int),
                         camera_sizes=np.array([[640, 480]]), meta={"pixel_origin": "colmap"})
    fixed, refine = apply_calibration(prob, calib, "fixed")
    assert refine == ()
    np.testing.assert_allclose(fixed.intrinsics[0, 2:4], mean[2:4] + 0.5)  # OpenCV -> COLMAP origin
    prior, refine = apply_calibration(prob, calib, "prior")
    assert set(refine) == set(d["params"])
    np.testing.assert_allclose(prior.intrinsic_prior_cov[0], cov)


def test_existing_output_needs_overwrite(cli_run, capsys):
    from jaxcal.cli import main

    _, out, _, paths = cli_run
    rc = main(["calibrate", *paths[:3], "--inner-corners", "9x6", "--out", str(out)])
    assert rc == 2
    assert "--overwrite" in capsys.readouterr().err


def test_no_board_anywhere_suggests_checking_the_inner_corner_count(tmp_path, capsys):
    import cv2

    from jaxcal.cli import main

    for i in range(3):
        cv2.imwrite(str(tmp_path / f"b{i}.png"), np.full((120, 160), 50 * i, np.uint8))
    rc = main(["calibrate", *(str(tmp_path / f"b{i}.png") for i in range(3)), "--inner-corners", "9x6",
               "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--inner-corners" in err and "not found" in err


def test_bad_inner_corner_syntax_is_a_clear_error(tmp_path, capsys, sample_paths):
    from jaxcal.cli import main

    rc = main(["calibrate", str(sample_paths[0]), "--inner-corners", "nine", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "COLSxROWS" in capsys.readouterr().err


@pytest.mark.slow
def test_jaxcal_adjust_runs_with_the_calibration_fixed_and_as_prior(cli_run, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    from jaxcal.cli import main

    _, out, _, _ = cli_run
    d = json.loads((out / "calibration.json").read_text())
    opts = pycolmap.SyntheticDatasetOptions(
        num_rigs=1, num_cameras_per_rig=1, num_frames_per_rig=5, num_points3D=60,
        camera_model_id=pycolmap.CameraModelId.OPENCV, camera_width=640, camera_height=480,
        camera_params=list(d["params_colmap_origin"].values()))
    pycolmap.set_random_seed(1)
    rec = pycolmap.synthesize_dataset(opts)
    pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(point2D_stddev=0.5), rec)
    model = tmp_path / "model"
    model.mkdir()
    rec.write_text(str(model))
    for mode in ("fixed", "prior"):
        rc = main(["adjust", str(model), "--calibration", str(out / "calibration.json"),
                   "--calibration-mode", mode, "--out", str(tmp_path / mode), "--quiet"])
        assert rc == 0
    fixed = pycolmap.Reconstruction(str(tmp_path / "fixed" / "adjusted"))
    cam = next(iter(fixed.cameras.values()))
    # held fixed, in COLMAP's pixel origin (OpenCV's + 0.5 px)
    np.testing.assert_allclose(cam.params, list(d["params_colmap_origin"].values()), rtol=1e-12)


def test_scaled_calibration_halves_focal_and_moves_the_principal_point_about_the_pixel_corner(cli_run):
    _, out, _, _ = cli_run
    d = json.loads((out / "calibration.json").read_text())
    h = json.loads((out / "calibration_320x240.json").read_text())
    assert (h["width"], h["height"]) == (320, 240)
    assert h["params"]["fx"] == pytest.approx(d["params"]["fx"] / 2)
    assert h["params"]["cx"] == pytest.approx((d["params"]["cx"] + 0.5) / 2 - 0.5)
    assert h["params"]["k1"] == d["params"]["k1"]
    assert h["sigma"]["fy"] == pytest.approx(d["sigma"]["fy"] / 2)
    assert h["sigma"]["k2"] == pytest.approx(d["sigma"]["k2"])
