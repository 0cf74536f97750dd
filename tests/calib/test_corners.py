"""`jaxcal calibrate --corners FILE`: corners detected elsewhere (.npz or OpenCV FileStorage).

References: cv2.omnidir.calibrate run to convergence on OpenCV's omnidir tutorial corners
(tests/reference/omnidir_reference.json, made by make_omnidir_reference.py in a contrib venv),
and a simulated OCAM session with known truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxcal.calib.corners_io import read_corners
from jaxcal.cli import main
from jaxcal.io import FormatError

ROOT = Path(__file__).resolve().parents[2]
OMNI_XML = ROOT.parent / "shared" / "data" / "opencv_omnidir_corners" / "omni_calib_data.xml"
REF = json.loads((ROOT / "tests" / "reference" / "omnidir_reference.json").read_text())
needs_omni = pytest.mark.skipif(not OMNI_XML.is_file(), reason=f"{OMNI_XML} not mounted")

OCAM_TRUTH = np.array([300.0, 645.3, 478.6, -0.33, 0.03, -0.045, 1.0009, 4e-4, 0.0])


def _board(cols=9, rows=6, square=0.03):
    g = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * square
    return np.concatenate([g, np.zeros((len(g), 1))], 1)


def _write_storage(path: Path, obj, img, size):
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, mats in (("objectPoints", obj), ("imagePoints", img)):
        fs.startWriteStruct(key, cv2.FileNode_SEQ)
        for m in mats:
            fs.write("", np.asarray(m, np.float64).reshape(-1, 1, m.shape[-1]))
        fs.endWriteStruct()
    fs.startWriteStruct("imageSize", cv2.FileNode_SEQ)
    for v in size:
        fs.write("", int(v))
    fs.endWriteStruct()
    fs.release()


# ----------------------------------------------------------------------------- reader


@needs_omni
def test_reads_opencv_omnidir_sample_corners():
    c = read_corners(OMNI_XML)
    assert (c.width, c.height) == (1280, 960)
    assert len(c.views) == 15 and all(len(v.pixels) == 54 for v in c.views)
    assert c.views[0].object_points[1].tolist() == pytest.approx([0.2, 0.0, 0.0])


def test_npz_and_storage_round_trip_and_nan_marks_an_unseen_corner(tmp_path):
    obj = np.stack([_board()] * 3)
    img = np.random.default_rng(0).uniform(0, 600, (3, 54, 2))
    img[1, 5] = np.nan
    np.savez(tmp_path / "c.npz", object_points=obj, image_points=img, image_size=[640, 480],
             image_names=np.array(["a.png", "b.png", "c.png"]))
    c = read_corners(tmp_path / "c.npz")
    assert [len(v.pixels) for v in c.views] == [54, 53, 54] and c.image_names == ["a.png", "b.png", "c.png"]
    assert 5 not in c.views[1].point_ids
    _write_storage(tmp_path / "c.yml", list(obj), list(np.nan_to_num(img)), (640, 480))
    s = read_corners(tmp_path / "c.yml")
    assert (s.width, s.height) == (640, 480)
    np.testing.assert_array_equal(s.views[2].pixels, img[2])
    np.testing.assert_array_equal(s.views[0].object_points, obj[0])


def test_one_board_serves_every_view(tmp_path):
    np.savez(tmp_path / "c.npz", object_points=_board(), image_points=np.zeros((4, 54, 2)),
             image_size=[640, 480])
    assert len(read_corners(tmp_path / "c.npz").views) == 4


def test_inconsistent_counts_name_the_file_and_the_view(tmp_path):
    obj = [_board()] * 3
    img = [np.zeros((54, 2)), np.zeros((54, 2)), np.zeros((53, 2))]
    _write_storage(tmp_path / "bad.xml", obj, img, (640, 480))
    with pytest.raises(FormatError) as e:
        read_corners(tmp_path / "bad.xml")
    assert str(e.value).startswith(str(tmp_path / "bad.xml")) and "view 2" in str(e.value)
    assert "54 object points but 53 image points" in str(e.value)
    np.savez(tmp_path / "bad.npz", object_points=np.zeros((3, 54, 3)), image_points=np.zeros((3, 48, 2)),
             image_size=[640, 480])
    with pytest.raises(FormatError, match=r"bad\.npz: view 0: 54 object points but 48"):
        read_corners(tmp_path / "bad.npz")
    _write_storage(tmp_path / "views.yml", obj[:2], img[:2] + [img[0]], (640, 480))
    with pytest.raises(FormatError, match="2 views but image points 3"):
        read_corners(tmp_path / "views.yml")


@pytest.mark.parametrize("case", ["missing_key", "bad_size", "bad_shape", "suffix", "not_npz"])
def test_malformed_corner_files_are_format_errors(tmp_path, case):
    p = tmp_path / "c.npz"
    if case == "missing_key":
        np.savez(p, object_points=np.zeros((1, 4, 3)), image_points=np.zeros((1, 4, 2)))
        match = "missing array.*image_size"
    elif case == "bad_size":
        np.savez(p, object_points=np.zeros((1, 4, 3)), image_points=np.zeros((1, 4, 2)), image_size=[640])
        match = "image size"
    elif case == "bad_shape":
        np.savez(p, object_points=np.zeros((1, 4, 2)), image_points=np.zeros((1, 4, 2)), image_size=[6, 4])
        match = "object_points must have shape"
    elif case == "suffix":
        p = tmp_path / "c.txt"
        p.write_text("1 2 3")
        match = "unknown corners format"
    else:
        p.write_text("not a zip")
        match = "not a readable .npz"
    with pytest.raises(FormatError, match=match):
        read_corners(p)


def test_cli_bad_corners_file_is_one_line_exit_2_and_leaves_no_output(tmp_path, capsys):
    obj = [_board()] * 3
    _write_storage(tmp_path / "bad.xml", obj, [np.zeros((54, 2))] * 2 + [np.zeros((50, 2))], (640, 480))
    out = tmp_path / "out"
    rc = main(["calibrate", "--corners", str(tmp_path / "bad.xml"), "--model", "MEI", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("jaxcal calibrate: error:") and "bad.xml" in err[0] and "view 2" in err[0]
    assert not out.exists()
    rc = main(["calibrate", "--out", str(out)])
    assert rc == 2 and "--corners" in capsys.readouterr().err
    rc = main(["calibrate", "x.png", "--corners", str(tmp_path / "bad.xml"), "--out", str(out)])
    assert rc == 2 and "not both" in capsys.readouterr().err and not out.exists()


# ----------------------------------------------------------------------------- calibrations


@needs_omni
def test_mei_calibration_of_the_omnidir_sample_matches_cv2_omnidir(tmp_path, capsys):
    out = tmp_path / "mei"
    rc = main(["calibrate", "--corners", str(OMNI_XML), "--model", "MEI", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["model"] == "MEI" and (cal["width"], cal["height"]) == (1280, 960)
    ref = REF["calibration"]["converged_fix_skew"]
    assert len(ref["views_used"]) == 15 and cal["num_views_used"] == 15
    p = cal["params"]
    assert p["xi"] == pytest.approx(ref["xi"], rel=1e-3)
    assert p["fx"] == pytest.approx(ref["K"][0][0], rel=1e-3)
    assert p["fy"] == pytest.approx(ref["K"][1][1], rel=1e-3)
    assert cal["rms_px"] == pytest.approx(ref["rms_px"], rel=1e-2)
    # cv2.omnidir's YAML layout beside it, with the same values
    import cv2

    fs = cv2.FileStorage(str(out / "calibration_opencv.yml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("model").string() == "omnidir"
    assert float(fs.getNode("xi").mat().ravel()[0]) == pytest.approx(p["xi"], rel=1e-12)
    assert fs.getNode("camera_matrix").mat()[0, 0] == pytest.approx(p["fx"], rel=1e-12)


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_ocam_fit_of_a_simulated_session_recovers_the_truth_within_3_sigma(tmp_path, capsys):
    from jaxcal.calib import Board
    from jaxcal.calib.synthetic import simulate_session

    views = simulate_session("OCAM", OCAM_TRUTH, 1280, 960, Board("chessboard", 9, 6, 0.03),
                             num_views=20, noise_px=0.3, seed=3, max_tilt_deg=40, fill=(0.3, 0.6),
                             spread=0.9)
    np.savez(tmp_path / "sim.npz", object_points=np.stack([v.object_points for v in views]),
             image_points=np.stack([v.pixels for v in views]), image_size=[1280, 960])
    out = tmp_path / "ocam"
    rc = main(["calibrate", "--corners", str(tmp_path / "sim.npz"), "--model", "OCAM", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert "e held at its start" in capsys.readouterr().out
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["fixed"] == ["e"] and cal["params"]["e"] == 0.0
    for i, name in enumerate(cal["param_names"]):
        if name == "e":
            continue
        z = (cal["params"][name] - OCAM_TRUTH[i]) / cal["sigma"][name]
        assert abs(z) < 3, (name, cal["params"][name], OCAM_TRUTH[i], cal["sigma"][name])
    assert cal["rms_px"] == pytest.approx(0.3 * np.sqrt(2), rel=0.1)
    # OCamCalib's calib_results.txt beside it, read back to the same parameters
    from jaxcal.io.ocamcalib import read_ocamcalib

    back = read_ocamcalib(out / "calib_results.txt")
    np.testing.assert_allclose(back["params"], [cal["params"][n] for n in cal["param_names"]],
                               rtol=1e-12, atol=1e-9)
