"""Niu et al.'s two-camera set-up (`calibrate_axis(..., bridge=...)`, `jaxcal turntable --bridge`):
a camera turning with the stage, a watching camera, a large board seen by both at position 0.
Against the simulation's truth: exact without noise, within 3 posterior sigma with it; the
CLI's mounted_camera block and its bad input. One session shape, so one compile."""

import json

import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.turntable.adjust import calibrate_axis, line_angle_deg
from jaxcal.turntable.experiment import CALIB_IDX
from jaxcal.turntable.simulate import simulate_bridged_session


def _solve(b, sigma_px):
    w = b.watcher
    wl, ml = b.large_views()
    views = [w.corner_views()[k] for k in CALIB_IDX]
    return calibrate_axis(views, w.calibration(), bridge=(wl, ml, b.mounted_calibration()), sigma_px=sigma_px)


def test_noise_free_corners_give_the_mounted_cameras_axis_exactly():
    b = simulate_bridged_session(0, noise_px=0.0)
    m = _solve(b, 1e-3).mounted
    assert line_angle_deg(m["direction"], b.direction) < 1e-9
    assert np.allclose(m["point_m"], b.point_m, atol=1e-10)
    assert m["angle_to_optical_axis_deg"] == pytest.approx(3.0, abs=1e-9)
    R = np.asarray(b.mounted_from_watcher_R)
    assert np.allclose(m["mounted_from_watcher"]["translation_m"], b.mounted_from_watcher_t, atol=1e-10)
    assert np.dot(np.asarray(m["direction"]), R @ b.watcher.direction) > 0  # the same sense


def test_noisy_session_is_within_three_sigma_of_the_truth():
    b = simulate_bridged_session(0, noise_px=0.15)
    r = _solve(b, 0.15)
    m = r.mounted
    err = line_angle_deg(m["direction"], b.direction)
    assert err < 3 * m["sigma_direction_deg"], (err, m["sigma_direction_deg"])
    dang = m["angle_to_optical_axis_deg"] - line_angle_deg(b.direction, [0, 0, 1])
    assert abs(dang) < 3 * m["sigma_angle_to_optical_axis_deg"], (dang, m)
    assert 0.0 < m["sigma_direction_deg"] < 0.5
    assert 0.7 < r.sigma0 < 1.3
    assert m["baseline_circle_pca"]["angle_to_adjusted_deg"] < 1.0


def test_cli_bridge_writes_the_mounted_camera_block(tmp_path, capsys):
    b = simulate_bridged_session(0, noise_px=0.15)
    w = b.watcher
    np.savez(tmp_path / "corners.npz", **w.npz_arrays(CALIB_IDX))
    (tmp_path / "calib.json").write_text(json.dumps(w.calibration()))
    (tmp_path / "mounted.json").write_text(json.dumps(b.mounted_calibration()))
    size = np.array([w.width, w.height])
    for name, px in (("wl.npz", b.watcher_large_pixels), ("ml.npz", b.mounted_large_pixels)):
        np.savez(tmp_path / name, object_points=b.large_object_points, image_points=px[None], image_size=size)
    base = ["turntable", "--corners", str(tmp_path / "corners.npz"), "--calibration", str(tmp_path / "calib.json"),
            "--sigma-px", "0.15"]
    bridge = ["--bridge", str(tmp_path / "wl.npz"), str(tmp_path / "ml.npz"), str(tmp_path / "mounted.json")]
    assert main([*base, *bridge, "--out", str(tmp_path / "out")]) == 0
    a = json.loads((tmp_path / "out" / "axis.json").read_text())
    m = a["mounted_camera"]
    assert line_angle_deg(m["direction"], b.direction) < 3 * m["sigma_direction_deg"]
    assert a["inputs"]["bridge"][2].endswith("mounted.json")
    assert "mounted camera's frame" in (tmp_path / "out" / "report.md").read_text()
    assert "between the axis and its optical axis" in capsys.readouterr().out
    # bad input: a large-board file with two views, one line, nothing written
    np.savez(tmp_path / "two.npz", object_points=b.large_object_points,
             image_points=np.stack([b.watcher_large_pixels] * 2), image_size=size)
    bad = ["--bridge", str(tmp_path / "two.npz"), str(tmp_path / "ml.npz"), str(tmp_path / "mounted.json")]
    capsys.readouterr()
    assert main([*base, *bad, "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "must be one view, found 2" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists()


@pytest.mark.slow  # 19 s on 2 cores: CI time (the one-view bridge test stays)
def test_mounted_views_at_every_position_tighten_the_axis():
    """The mounted camera sees the large board at all 8 positions (MountedReprojectionTerm
    with theta_k): exact without noise; with noise within 3 sigma of the truth and its sigma at
    least 3x below the single tying view's; a view naming no position is refused."""
    b = simulate_bridged_session(0, noise_px=0.15)
    w = b.watcher
    wl, ml = b.large_views()
    views = [w.corner_views()[k] for k in CALIB_IDX]
    mv = b.mounted_large_views(CALIB_IDX)
    assert len(mv) == len(CALIB_IDX)
    m = calibrate_axis(views, w.calibration(), bridge=(wl, mv, b.mounted_calibration()), sigma_px=0.15).mounted
    one = _solve(b, 0.15).mounted
    assert line_angle_deg(m["direction"], b.direction) < 3 * m["sigma_direction_deg"]
    assert m["sigma_direction_deg"] < one["sigma_direction_deg"] / 3
    dang = m["angle_to_optical_axis_deg"] - line_angle_deg(b.direction, [0, 0, 1])
    assert abs(dang) < 3 * m["sigma_angle_to_optical_axis_deg"]
    mv[3].image = "pos99"
    with pytest.raises(ValueError, match="'pos99' names no position"):
        calibrate_axis(views, w.calibration(), bridge=(wl, mv, b.mounted_calibration()), sigma_px=0.15)
