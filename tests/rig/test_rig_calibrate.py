"""calibrate_rig end to end on simulated detections (mono calibrations, initial extrinsics,
the joint adjustment) and its outputs; the bad-input cases of the issue. The joint solve has
the shape of tests/rig/test_rig_adjust.py's (2 cameras, 12 frames), so it shares its compile."""

import json

import numpy as np
import pytest

from jaxcal.calib.checkerboard import Board, Detection
from jaxcal.rig.calibrate import calibrate_rig, pair_frames
from jaxcal.rig.synthetic import rig_detections, simulate_rig, stereo_extrinsics

cv2 = pytest.importorskip("cv2")

K_TRUE = np.array([[800.0, 805.0, 640.0, 360.0, -0.10, 0.05, 0.001, -0.0005],
                   [790.0, 792.0, 650.0, 350.0, -0.12, 0.06, -0.001, 0.0005]])
SIZE = (1280, 720)


@pytest.fixture(scope="module")
def sim():
    return simulate_rig("OPENCV", K_TRUE, [SIZE, SIZE], stereo_extrinsics(seed=0), Board(),
                        num_frames=12, seed=1, noise_px=0.3, min_points=54)


@pytest.fixture(scope="module")
def rig(sim):
    dets = rig_detections(sim, ["left", "right"])
    d = dets["right"][11]  # the right camera missed the board in the last frame
    dets["right"][11] = Detection(d.image, False, np.zeros((0, 2)), np.zeros(0, np.int64), *SIZE)
    # the detector's 180-degree ambiguity: the corners of one view listed from the other end
    d = dets["right"][3]
    dets["right"][3] = Detection(d.image, True, d.pixels[::-1].copy(), d.point_ids, *SIZE)
    log = []
    rc = calibrate_rig(dets, Board(), engine="dense", log=log.append)
    rc.test_log = log
    return rc


def _rot_err(Ra, Rb):
    return cv2.Rodrigues(Ra @ Rb.T)[0].ravel()


def test_calibrate_rig_recovers_the_extrinsics_and_lists_the_skipped_frame(sim, rig):
    assert rig.solution.summary.success
    R, t = rig.sensor_from_rig(1)
    sw, st = rig.solution.extrinsic_sigmas(1)
    assert np.all(np.abs(_rot_err(R, sim.sensor_from_rig_R[1]) / sw) < 3)
    assert np.all(np.abs((t - sim.sensor_from_rig_t[1]) / st) < 3)
    assert rig.frames_used == list(range(11))
    assert any("reversed" in m and "right_003.png" in m for m in rig.test_log), rig.test_log
    assert [k["frame"] for k in rig.skipped_frames] == [11]
    assert "one camera" in rig.skipped_frames[0]["reason"]
    # the one-camera frame still serves the left camera's intrinsics
    assert np.sum((rig.obs.camera == 0) & (rig.obs.frame == 11)) == 54
    # epipolar distances: two images' noise (0.3 px each) projected on the line normal
    assert 0.3 < rig.epipolar_rms_px < 0.6
    assert abs(rig.ranging["error_percent"]) < 0.5


def test_rig_json_follows_the_contract(rig, tmp_path):
    from jaxcal.rig.outputs import write_rig_outputs

    files = write_rig_outputs(rig, tmp_path)
    d = json.loads((tmp_path / "rig.json").read_text())
    assert {"cameras", "extrinsics", "rms_px", "epipolar_rms_px", "baseline_m", "frames_used"} <= set(d)
    assert [c["name"] for c in d["cameras"]] == ["left", "right"]
    for c in d["cameras"]:
        assert {"name", "model", "width", "height", "params", "rms_px"} <= set(c)
        assert list(c["params"]) == ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]
    e0, e1 = d["extrinsics"]
    assert e0["sensor_from_rig"] == {"quat_wxyz": [1.0, 0.0, 0.0, 0.0], "translation_m": [0.0, 0.0, 0.0]}
    q = np.array(e1["sensor_from_rig"]["quat_wxyz"])
    from jaxcal.geometry.so3_np import matrix_from_quat

    R, t = rig.sensor_from_rig(1)
    np.testing.assert_allclose(matrix_from_quat(q[None])[0], R, atol=1e-12)
    np.testing.assert_allclose(e1["sensor_from_rig"]["translation_m"], t, atol=1e-15)
    assert np.isclose(d["baseline_m"], np.linalg.norm(t), rtol=1e-12)
    assert d["frames_used"] == 11 and len(e1["sigma_rotation_deg_xyz"]) == 3
    assert e1["sigma_rotation_deg"] == pytest.approx(np.linalg.norm(e1["sigma_rotation_deg_xyz"]))
    assert e1["sigma_translation_m"] == pytest.approx(np.linalg.norm(e1["sigma_translation_m_xyz"]))
    # the OpenCV stereo file reads back with cv2 and holds the rig's R, T (x2 = R x1 + T)
    fs = cv2.FileStorage(str(files["opencv_stereo"]), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("R").mat(), R, atol=1e-15)
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), t, atol=1e-15)
    for key in ("E", "F", "R1", "R2", "P1", "P2", "Q", "M1", "D1", "M2", "D2"):
        assert fs.getNode(key).mat() is not None, key
    fs.release()
    yaml = pytest.importorskip("yaml")  # PyYAML: not a jaxcal dependency

    chain = yaml.safe_load((tmp_path / "camchain.yaml").read_text())
    T = np.array(chain["cam1"]["T_cn_cnm1"])
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-14)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-14)
    assert chain["cam0"]["distortion_model"] == "radtan" and chain["cam1"]["resolution"] == list(SIZE)
    ros = yaml.safe_load((tmp_path / "camera_info_right.yaml").read_text())
    assert ros["camera_name"] == "right" and len(ros["projection_matrix"]["data"]) == 12
    report = (tmp_path / "report.md").read_text()
    assert "Ranging check" in report and "epipolar_histogram.png" in report
    assert (tmp_path / "epipolar_histogram.png").stat().st_size > 1000


# ----------------------------------------------------------------------------- bad input


def _dets(sim, names=("left", "right")):
    return rig_detections(sim, list(names))


def test_mismatched_frame_counts_say_how_frames_are_paired(sim):
    dets = _dets(sim)
    dets["right"] = dets["right"][:-1]
    with pytest.raises(ValueError, match="sorted file name order.*--pairs"):
        calibrate_rig(dets, Board())


def test_a_camera_without_shared_frames_is_named(sim):
    dets = _dets(sim)
    dets["side"] = [Detection(d.image.replace("left", "side"), d.found, d.pixels, d.point_ids, *SIZE)
                    for d in dets["left"]]
    blank = lambda d: Detection(d.image, False, np.zeros((0, 2)), np.zeros(0, np.int64), *SIZE)  # noqa: E731
    dets["side"] = [d if f >= 9 else blank(d) for f, d in enumerate(dets["side"])]
    for n in ("left", "right"):
        dets[n] = [blank(d) if f >= 9 else d for f, d in enumerate(dets[n])]
    with pytest.raises(ValueError, match="camera 'side' sees the board in no frame together"):
        calibrate_rig(dets, Board())


def test_images_of_different_size_within_a_camera_are_named(sim):
    dets = _dets(sim)
    d = dets["right"][4]
    dets["right"][4] = Detection(d.image, True, d.pixels, d.point_ids, 640, 360)
    with pytest.raises(ValueError, match="camera 'right': image right_004.png is 640x360"):
        calibrate_rig(dets, Board())


def test_pairs_file_rows_and_errors(tmp_path):
    names = {"left": ["a1.png", "a2.png", "a3.png"], "right": ["b1.png", "b3.png"]}
    p = tmp_path / "pairs.csv"
    p.write_text("left,right\na1.png,b1.png\na2.png,\na3.png,b3.png\n")
    assert pair_frames(names, p) == [{"left": "a1.png", "right": "b1.png"}, {"left": "a2.png"},
                                     {"left": "a3.png", "right": "b3.png"}]
    p.write_text("left,right\na1.png,b2.png\n")
    with pytest.raises(ValueError, match="row 2.*'right' has no image 'b2.png'"):
        pair_frames(names, p)
    p.write_text("left,center\na1.png,b1.png\n")
    with pytest.raises(ValueError, match="pairs.csv:1: header .* lacks camera"):
        pair_frames(names, p)
    with pytest.raises(ValueError, match="different numbers of images"):
        pair_frames(names)


def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys):
    from jaxcal.cli import main

    def err(argv):
        assert main(argv) == 2
        return capsys.readouterr().err.strip()

    base = ["calibrate-rig", "--inner-corners", "9x6", "--out", str(tmp_path / "out")]
    assert "at least 2 --camera" in err(base + ["--camera", "left", str(tmp_path / "x*.png")])
    msg = err(base + ["--camera", "left", str(tmp_path / "l*.png"), "--camera", "right",
                      str(tmp_path / "r*.png")])
    assert "--camera left" in msg and "matches no file" in msg
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"l{i}.png"), np.full((48, 64), 128, np.uint8))
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"r{i}.png"), np.full((48, 64), 128, np.uint8))
    msg = err(base + ["--camera", "left", str(tmp_path / "l*.png"), "--camera", "right",
                      str(tmp_path / "r*.png")])
    assert "sorted file name order" in msg and len(msg.splitlines()) == 1
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("x")
    msg = err(base + ["--camera", "left", str(tmp_path / "l*.png"), "--camera", "right",
                      str(tmp_path / "r*.png")])
    assert "--overwrite" in msg
    msg = err(base + ["--camera", "a", str(tmp_path / "l0.png"), "--camera", "a", str(tmp_path / "r0.png")])
    assert "'a' is given twice" in msg


def test_holdout_frames_validate_the_rig_on_views_not_adjusted(sim, tmp_path):
    """--holdout 2: frames 4 and 7 (of 0-11) leave the adjustment; their corners' epipolar error under
    the calibrated rig is of the adjusted frames' size (both: two images' 0.3 px noise), and the
    board square triangulated from them is right; the truth is still within 3 sigma."""
    from jaxcal.rig.calibrate import rig_dict

    dets = rig_detections(sim, ["left", "right"])
    rc = calibrate_rig(dets, Board(), engine="dense", holdout=2)
    h = rc.holdout
    assert h["frames"] == [4, 7] and 4 not in rc.frames_used and 7 not in rc.frames_used
    assert len(rc.frames_used) == 10 and h["num_corners"] == 4 * 54
    assert 0.3 < h["epipolar_rms_px"] < 0.6 and 0.6 < h["epipolar_ratio"] < 1.6
    assert abs(h["ranging"]["error_percent"]) < 0.5 and h["ranging"]["num_frames"] == 2
    R, t = rc.sensor_from_rig(1)
    sw, st = rc.solution.extrinsic_sigmas(1)
    assert np.all(np.abs(_rot_err(R, sim.sensor_from_rig_R[1]) / sw) < 3)
    assert json.loads(json.dumps(rig_dict(rc)))["holdout"]["frames"] == [4, 7]
    with pytest.raises(ValueError, match="at least 3 must stay in the adjustment"):
        calibrate_rig(dets, Board(), engine="dense", holdout=10)
