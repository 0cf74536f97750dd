"""`jaxcal project` / `jaxcal unproject` from CSV and NPY files, and their input errors."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.camera import cam_ray_from_img, img_from_cam
from jaxcal.cli import main

PARAMS = "500,505,320.5,240.25,-0.2,0.05,0.001,-0.0005"
P = np.array([float(t) for t in PARAMS.split(",")])


def test_project_csv_then_unproject_npy_round_trips(tmp_path, capsys):
    pts = np.array([[0.1, -0.2, 1.0], [0.3, 0.2, 2.0], [0.0, 0.0, -1.0]])
    src = tmp_path / "pts.csv"
    src.write_text("x,y,z\n" + "\n".join(",".join(str(float(v)) for v in r) for r in pts) + "\n")
    out = tmp_path / "px.csv"
    assert main(["project", str(src), "--model", "OPENCV", "--params", PARAMS, "--out", str(out)]) == 0
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    uv, valid = img_from_cam("OPENCV", P, pts)
    np.testing.assert_allclose(got[:, :2], np.asarray(uv), rtol=0, atol=1e-12)
    assert got[:, 2].tolist() == [1.0, 1.0, 0.0]
    np.save(tmp_path / "px.npy", got[:2, :2])
    rays = tmp_path / "rays.npy"
    assert main(["unproject", str(tmp_path / "px.npy"), "--model", "OPENCV", "--params", PARAMS,
                 "--out", str(rays)]) == 0
    r = np.load(rays)
    np.testing.assert_allclose(r[:, :3], np.c_[pts[:2, :2] / pts[:2, 2:], np.ones(2)], atol=1e-12)
    assert r[:, 3].tolist() == [1.0, 1.0]


def test_unproject_fisheye_writes_unit_rays_to_stdout(tmp_path, capsys):
    params = "200,201,320,240,0.05,-0.01,0.002,-0.0005"
    src = tmp_path / "px.csv"
    src.write_text("320 240\n600 240\n")
    assert main(["unproject", str(src), "--model", "OPENCV_FISHEYE", "--params", params]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "x,y,z,valid"
    got = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    ref, _ = cam_ray_from_img("OPENCV_FISHEYE", np.array([float(t) for t in params.split(",")]),
                              np.array([[320.0, 240.0], [600.0, 240.0]]))
    np.testing.assert_allclose(got[:, :3], np.asarray(ref), atol=1e-12)


@pytest.mark.parametrize(
    "content, argv_extra, message",
    [("0.1,0.2,1\n0.1,nan,1\n", [], "pts.csv:2: NaN/inf"),
     ("0.1,0.2\n", [], "pts.csv:1: expected 3 values per row, got 2"),
     ("0.1,0.2,1\n", ["--params", "1,2,3"], "OPENCV expects 8 values ['fx', 'fy'"),
     ("0.1,0.2,1\n", ["--model", "OPENCVV"], "Unknown camera model 'OPENCVV'"),
     ("0.1,0.2,1\n", ["--params", "500,505,320,240,nan,0,0,0"], "non-finite value for ['k1']")],
)
def test_bad_input_is_a_one_line_cli_error(tmp_path, capsys, content, argv_extra, message):
    src = tmp_path / "pts.csv"
    src.write_text(content)
    argv = ["project", str(src), "--model", "OPENCV", "--params", PARAMS]
    for i in range(0, len(argv_extra), 2):
        argv[argv.index(argv_extra[i]) + 1] = argv_extra[i + 1]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_existing_output_is_not_overwritten_without_flag(tmp_path, capsys):
    src = tmp_path / "pts.csv"
    src.write_text("0.1,0.2,1\n")
    out = tmp_path / "px.csv"
    out.write_text("keep me")
    argv = ["project", str(src), "--model", "OPENCV", "--params", PARAMS, "--out", str(out)]
    assert main(argv) == 2
    assert out.read_text() == "keep me"
    assert main(argv + ["--overwrite"]) == 0
    assert out.read_text().startswith("u,v,valid")
