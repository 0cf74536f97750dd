"""`jaxcal handeye` end to end on a small simulated session written as the contract's files
(poses.csv, corners.npz with image_names, calibration.json): handeye.json holds the contract
keys with X near the truth, report.md and the residual plot exist; bad inputs (single-axis
stations, millimetres, a non-orthonormal rotation, inconsistent corner counts (views of object vs image points)) exit 2 with
one line naming what and where, and write nothing."""

import json

import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.handeye.inputs import matrix_to_quat
from jaxcal.io.calibration import calibration_dict_from_params
from tests.handeye.helpers import rotation_error, session

pytest.importorskip("cv2")


def _write(tmp_path, s, rotation=None, translation=None, pixels=None, names=None):
    R = s.robot_rotation if rotation is None else rotation
    t = s.robot_translation if translation is None else translation
    names = s.names if names is None else names
    q = matrix_to_quat(R)
    rows = ["image,qw,qx,qy,qz,tx,ty,tz"] + [
        f"{n},{','.join(f'{v:.17g}' for v in qq)},{','.join(f'{v:.17g}' for v in tt)}"
        for n, qq, tt in zip(names, q, t)]
    poses = tmp_path / "poses.csv"
    poses.write_text("\n".join(rows) + "\n")
    corners = tmp_path / "corners.npz"
    pix = s.pixels if pixels is None else pixels
    np.savez(corners, object_points=np.broadcast_to(s.object_points, (len(pix),) + s.object_points.shape),
             image_points=pix, image_size=np.array([s.width, s.height]), image_names=np.array(s.names))
    calib = tmp_path / "calib.json"
    calib.write_text(json.dumps(calibration_dict_from_params(s.model, s.width, s.height, list(s.params),
                                                             pixel_origin="opencv")))
    return ["--robot-poses", str(poses), "--corners", str(corners), "--calibration", str(calib)]


def test_cli_end_to_end(tmp_path, capsys):
    s = session(seed=7)
    args = _write(tmp_path, s)
    out = tmp_path / "out"
    assert main(["handeye", *args, "--out", str(out)]) == 0
    d = json.loads((out / "handeye.json").read_text())
    for key in ("gripper_from_camera", "base_from_board", "sigma_rotation_deg", "sigma_translation_m",
                "rms_px", "stations_used"):
        assert key in d
    assert d["stations_used"] == s.names
    x = d["gripper_from_camera"]
    from jaxcal.handeye.inputs import quat_to_matrix

    Rx = quat_to_matrix(np.array([x["quat_wxyz"]]))[0]
    err_deg = np.degrees(rotation_error(Rx, s.x_rotation))
    assert np.all(np.abs(err_deg) < 4 * np.array(x["sigma_rotation_deg"]))
    assert np.all(np.abs(np.array(x["translation_m"]) - s.x_translation) < 4 * np.array(x["sigma_translation_m"]))
    # the contract's scalars: sqrt(trace) of X's rotation / translation covariance
    assert d["sigma_rotation_deg"] == pytest.approx(np.linalg.norm(x["sigma_rotation_deg"]), rel=1e-12)
    assert d["sigma_translation_m"] == pytest.approx(np.linalg.norm(x["sigma_translation_m"]), rel=1e-12)
    assert 0.5 < d["rms_px"] < 1.0
    assert (out / "report.md").read_text().startswith("# Hand-eye calibration (eye in hand)")
    assert (out / "residuals.png").stat().st_size > 10_000
    # an existing --out is refused without --overwrite
    capsys.readouterr()
    assert main(["handeye", *args, "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


def _single_axis(s):
    a = np.radians(np.linspace(0, 60, len(s.names)))
    c, sn = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -sn, z], -1), np.stack([sn, c, z], -1), np.stack([z, z, o], -1)], -2)


@pytest.mark.parametrize("case, match", [
    ("single_axis", "degenerate"),
    ("millimetres", "millimetres"),
    ("non_orthonormal", r"poses.csv:4: image 'station002': the rotation is not orthonormal"),
    ("inconsistent_corners", r"corners.npz: object points hold 11 views but image points 12"),
], ids=lambda v: v if isinstance(v, str) and " " not in v and ":" not in v else "")
def test_cli_bad_input(tmp_path, capsys, case, match):
    s = session(seed=8)
    if case == "single_axis":
        args = _write(tmp_path, s, rotation=_single_axis(s))
    elif case == "millimetres":
        args = _write(tmp_path, s, translation=s.robot_translation * 1000)
    else:
        args = _write(tmp_path, s)
    if case == "non_orthonormal":
        poses = tmp_path / "poses.csv"
        lines = poses.read_text().splitlines()
        f = lines[3].split(",")
        f[1] = str(float(f[1]) * 1.1)
        lines[3] = ",".join(f)
        poses.write_text("\n".join(lines) + "\n")
    if case == "inconsistent_corners":
        n = len(s.names)
        np.savez(tmp_path / "corners.npz", object_points=np.array([s.object_points] * (n - 1)),
                 image_points=s.pixels, image_size=np.array([s.width, s.height]),
                 image_names=np.array(s.names))
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["handeye", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("jaxcal handeye: error: ")
    import re

    assert re.search(match, err), err
    assert not out.exists()
