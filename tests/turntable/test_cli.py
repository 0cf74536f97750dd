"""`jaxcal turntable` end to end on a rendered session (truth from jaxcal.turntable.simulate),
and its bad input: one stderr line naming the file / view / image, exit 2, nothing written."""

import json

import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.turntable.experiment import CALIB_IDX
from jaxcal.turntable.simulate import simulate_session


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("turntable")
    s = simulate_session(5, noise_px=0.15)
    np.savez(d / "corners.npz", **s.npz_arrays(CALIB_IDX))
    (d / "calib.json").write_text(json.dumps(s.calibration()))
    rows = ["image,angle_deg"] + [f"{n},{a + 7.0:.6f}" for n, a in
                                  zip(s.names(CALIB_IDX), s.angle_deg[CALIB_IDX])]
    (d / "angles.csv").write_text("\n".join(rows) + "\n")
    return d, s


def _args(d, out, *extra):
    return ["turntable", "--corners", str(d / "corners.npz"), "--calibration",
            str(d / "calib.json"), "--out", str(out), *extra]


def test_turntable_cli_writes_the_axis_in_the_camera_frame(inputs, capsys):
    d, s = inputs
    out = d / "out"
    rc = main(_args(d, out, "--angles", str(d / "angles.csv")))
    assert rc == 0, capsys.readouterr().err
    ax = json.loads((out / "axis.json").read_text())
    for key in ("direction", "point_m", "sigma_direction_deg", "sigma_point_m", "rms_px"):
        assert key in ax
    assert set(ax["baseline_circle_pca"]) >= {"direction", "point_m", "angle_to_adjusted_deg"}
    direction, point = np.array(ax["direction"]), np.array(ax["point_m"])
    err_deg = np.degrees(np.arccos(min(1.0, direction @ s.direction)))  # same sign as the truth
    assert err_deg < 3 * ax["sigma_direction_deg"]
    assert np.all(np.abs(point - s.point_m) < 3 * np.array(ax["sigma_point_m"]) + 1e-9)
    base = np.array(ax["baseline_circle_pca"]["direction"])
    ang = np.degrees(np.arccos(min(1.0, abs(base @ direction))))
    assert ax["baseline_circle_pca"]["angle_to_adjusted_deg"] == pytest.approx(ang, abs=1e-6)
    # the encoder's offset (7 deg) is its zero: angles are relative to position 0
    pos = ax["positions"]
    assert [p["image"] for p in pos] == s.names(CALIB_IDX)
    np.testing.assert_allclose([p["angle_deg"] for p in pos], s.angle_deg[CALIB_IDX], atol=0.03)
    assert 0.18 < ax["rms_px"] < 0.24
    assert (out / "report.md").read_text().startswith("# Rotation-axis calibration")
    assert (out / "turntable.png").stat().st_size > 10_000
    # an existing --out is refused without --overwrite, replaced with it (angles unknown now)
    rc = main(_args(d, out))
    assert rc == 2 and "--overwrite" in capsys.readouterr().err
    assert main(_args(d, out, "--overwrite")) == 0
    ax2 = json.loads((out / "axis.json").read_text())
    assert ax2["positions"][1]["encoder_deg"] is None
    assert np.degrees(np.arccos(min(1.0, np.array(ax2["direction"]) @ s.direction))) < \
        3 * ax2["sigma_direction_deg"]


def _fails(capsys, argv, *needles):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("jaxcal turntable: error:")
    for n in needles:
        assert n in err[0], err[0]


def test_turntable_cli_refuses_bad_input(inputs, tmp_path, capsys):
    d, _ = inputs
    out = tmp_path / "out"
    # angles spanning too little of the circle (8 positions 2 deg apart)
    s = simulate_session(6, step_deg=2.0, num_positions=8)
    np.savez(tmp_path / "short.npz", **s.npz_arrays())
    _fails(capsys, ["turntable", "--corners", str(tmp_path / "short.npz"), "--calibration",
                    str(d / "calib.json"), "--out", str(out)], "span only", "deg of the circle")
    # inconsistent corners: one view with fewer image points than board points
    z = dict(np.load(d / "corners.npz"))
    img = list(z["image_points"])
    obj = np.broadcast_to(z["object_points"], (len(img),) + z["object_points"].shape).copy()
    np.savez(tmp_path / "bad.npz", object_points=obj[:, :62], image_points=z["image_points"],
             image_size=z["image_size"])
    _fails(capsys, ["turntable", "--corners", str(tmp_path / "bad.npz"), "--calibration",
                    str(d / "calib.json"), "--out", str(out)], "bad.npz", "view 0")
    # one board per session: a view whose board points differ
    obj2 = obj.copy()
    obj2[3, 5] += 0.001
    np.savez(tmp_path / "two_boards.npz", object_points=obj2, image_points=z["image_points"],
             image_size=z["image_size"])
    _fails(capsys, ["turntable", "--corners", str(tmp_path / "two_boards.npz"), "--calibration",
                    str(d / "calib.json"), "--out", str(out)], "view 3", "object point 5")
    # an angles file missing an image, and one with a bad number (file and line)
    (tmp_path / "a.csv").write_text("image,angle_deg\npos00,0\npos03,45\n")
    _fails(capsys, _args(d, out, "--angles", str(tmp_path / "a.csv")), "a.csv", "pos06")
    (tmp_path / "b.csv").write_text("image,angle_deg\npos00,0\npos03,x45\n")
    _fails(capsys, _args(d, out, "--angles", str(tmp_path / "b.csv")), "b.csv:3", "not a number")
    # a calibration for another image size
    cal = json.loads((d / "calib.json").read_text())
    cal["width"] = 640
    (tmp_path / "c.json").write_text(json.dumps(cal))
    _fails(capsys, ["turntable", "--corners", str(d / "corners.npz"), "--calibration",
                    str(tmp_path / "c.json"), "--out", str(out)], "c.json", "640x1024")
    _fails(capsys, _args(d, out, "--sigma-px", "0"), "--sigma-px")
    assert not out.exists()
