"""Slow rig checks (run with -m slow): a non-overlapping 4-camera ring tied only through the
board's motion, a Monte Carlo of the posterior sigmas, and the CLI on rendered images."""

import json

import numpy as np
import pytest

from jaxcal.calib.checkerboard import Board
from jaxcal.rig.adjust import RigObservations, adjust_rig
from jaxcal.rig.synthetic import (pixel_rays, render_board, ring_extrinsics, simulate_rig,
                                  stereo_extrinsics)

cv2 = pytest.importorskip("cv2")
pytestmark = pytest.mark.slow


def _rot_err(Ra, Rb):
    return cv2.Rodrigues(Ra @ Rb.T)[0].ravel()


def _jitter(rng, R, t, s=2e-3):
    dR = np.stack([cv2.Rodrigues(rng.normal(0, s, 3))[0] for _ in range(len(R))])
    return dR @ R, t + rng.normal(0, s, t.shape)


def test_non_overlapping_ring_is_tied_through_the_board_motion():
    K = np.array([[400.0, 402.0, 320.0, 240.0, -0.05, 0.01, 0.0, 0.0]] * 4)
    sim = simulate_rig("OPENCV", K, [(640, 480)] * 4, ring_extrinsics(4, 80.0, 0.1),
                       Board("chessboard", 30, 16, 0.05), num_frames=16, seed=3,
                       distance_m=(0.7, 1.0), aim_yaw_deg=(-250, 0), max_tilt_deg=20,
                       lateral_m=0.2, min_points=12)
    o = sim.obs
    # keep each corner of a frame in one camera only: no corner is seen by two cameras
    seen = set()
    keep = []
    for k, (f, i) in enumerate(zip(o.frame, sim.point_ids)):
        keep.append((int(f), int(i)) not in seen)
        seen.add((int(f), int(i)))
    k = np.flatnonzero(keep)
    obs = RigObservations(o.camera[k], o.frame[k], o.points[k], o.pixels[k])
    rng = np.random.default_rng(0)
    Rs, ts = _jitter(rng, sim.sensor_from_rig_R, sim.sensor_from_rig_t)
    Rs[0], ts[0] = np.eye(3), np.zeros(3)
    sol, res = adjust_rig("OPENCV", K, (Rs, ts), _jitter(rng, sim.rig_from_board_R, sim.rig_from_board_t),
                          obs)
    assert res.summary.success, res.summary.brief()
    for c in range(1, 4):
        sw, st = sol.extrinsic_sigmas(c)
        zr = _rot_err(sol.sensor_from_rig_R[c], sim.sensor_from_rig_R[c]) / sw
        zt = (sol.sensor_from_rig_t[c] - sim.sensor_from_rig_t[c]) / st
        assert np.all(np.abs(zr) < 3) and np.all(np.abs(zt) < 3), (c, zr, zt)


def _ring_session(num_cameras, yaw_step_deg, seed, noise_px=0.3):
    K = np.array([[400.0, 402.0, 320.0, 240.0, -0.05, 0.01, 0.0, 0.0]] * num_cameras)
    span = yaw_step_deg * (num_cameras - 1)
    return K, simulate_rig("OPENCV", K, [(640, 480)] * num_cameras,
                           ring_extrinsics(num_cameras, yaw_step_deg, 0.1), Board("chessboard", 30, 16, 0.05),
                           num_frames=6 * num_cameras, seed=seed, distance_m=(0.7, 1.0),
                           aim_yaw_deg=(-span - 20, 20), max_tilt_deg=20, lateral_m=0.2, min_points=12,
                           noise_px=noise_px)


@pytest.mark.parametrize("num_cameras, yaw_step_deg", [(4, 25.0), (6, 25.0), (6, 60.0)])
def test_multi_camera_rings_recover_the_truth_within_3_sigma(num_cameras, yaw_step_deg):
    """4 and 6 cameras, overlapping (25 deg apart, 57 deg fields of view) and not (60 deg),
    intrinsics refined jointly: every sensor_from_rig within 3 posterior sigma of the truth."""
    K, sim = _ring_session(num_cameras, yaw_step_deg, seed=num_cameras)
    rng = np.random.default_rng(1)
    Rs, ts = _jitter(rng, sim.sensor_from_rig_R, sim.sensor_from_rig_t)
    Rs[0], ts[0] = np.eye(3), np.zeros(3)
    K0 = K * np.array([1.01, 0.99, 1.0, 1.0, 0.9, 1.1, 1.0, 1.0])
    sol, res = adjust_rig("OPENCV", K0, (Rs, ts), _jitter(rng, sim.rig_from_board_R, sim.rig_from_board_t),
                          sim.obs)
    assert res.summary.success, res.summary.brief()
    for c in range(1, num_cameras):
        sw, st = sol.extrinsic_sigmas(c)
        zr = _rot_err(sol.sensor_from_rig_R[c], sim.sensor_from_rig_R[c]) / sw
        zt = (sol.sensor_from_rig_t[c] - sim.sensor_from_rig_t[c]) / st
        assert np.all(np.abs(zr) < 3) and np.all(np.abs(zt) < 3), (c, zr, zt)


def test_monte_carlo_spread_of_a_four_camera_ring_matches_the_posterior_sigma():
    """40 noise draws of one 4-camera overlapping session: the spread of every camera's
    sensor_from_rig (rotation and translation per axis, 18 ratios) over its mean posterior sigma:
    their mean within 10 %, each within 30 % (a ratio's sampling sd at 40 draws is ~0.11, so a
    20 % band per ratio would fail one in fourteen by chance alone)."""
    K, sim = _ring_session(4, 25.0, seed=4, noise_px=0.0)
    rng = np.random.default_rng(12)
    errs, sig = [], []
    for trial in range(40):
        o = sim.obs
        obs = RigObservations(o.camera, o.frame, o.points, sim.pixels_true + rng.normal(0, 0.3, o.pixels.shape))
        Rs, ts = _jitter(rng, sim.sensor_from_rig_R, sim.sensor_from_rig_t)
        Rs[0], ts[0] = np.eye(3), np.zeros(3)
        sol, res = adjust_rig("OPENCV", K, (Rs, ts), _jitter(rng, sim.rig_from_board_R, sim.rig_from_board_t), obs)
        assert res.summary.success
        errs.append(np.concatenate([np.concatenate([_rot_err(sol.sensor_from_rig_R[c], sim.sensor_from_rig_R[c]),
                                                    sol.sensor_from_rig_t[c] - sim.sensor_from_rig_t[c]])
                                    for c in range(1, 4)]))
        sig.append(np.concatenate([np.concatenate(sol.extrinsic_sigmas(c)) for c in range(1, 4)]))
    ratio = np.std(np.array(errs), axis=0, ddof=1) / np.mean(np.array(sig), axis=0)
    print("spread / sigma:", np.round(ratio, 3))
    assert np.all(np.abs(ratio - 1) < 0.3), ratio
    assert abs(np.mean(ratio) - 1) < 0.1, ratio


def test_monte_carlo_spread_matches_the_posterior_sigma():
    K = np.array([[800.0, 805.0, 640.0, 360.0, -0.10, 0.05, 0.001, -0.0005],
                  [790.0, 792.0, 650.0, 350.0, -0.12, 0.06, -0.001, 0.0005]])
    sim = simulate_rig("OPENCV", K, [(1280, 720)] * 2, stereo_extrinsics(seed=0), Board(),
                       num_frames=12, seed=1, noise_px=0.0, min_points=54)
    rng = np.random.default_rng(11)
    errs, sig = [], []
    for trial in range(100):
        o = sim.obs
        obs = RigObservations(o.camera, o.frame, o.points, sim.pixels_true + rng.normal(0, 0.3, o.pixels.shape))
        Rs, ts = _jitter(rng, sim.sensor_from_rig_R, sim.sensor_from_rig_t)
        Rs[0], ts[0] = np.eye(3), np.zeros(3)
        sol, res = adjust_rig("OPENCV", K, (Rs, ts), _jitter(rng, sim.rig_from_board_R, sim.rig_from_board_t),
                              obs)
        assert res.summary.success
        errs.append(np.concatenate([_rot_err(sol.sensor_from_rig_R[1], sim.sensor_from_rig_R[1]),
                                    sol.sensor_from_rig_t[1] - sim.sensor_from_rig_t[1]]))
        sig.append(np.concatenate(sol.extrinsic_sigmas(1)))
    spread = np.std(np.array(errs), axis=0, ddof=1)
    ratio = spread / np.mean(np.array(sig), axis=0)
    assert np.all(np.abs(ratio - 1) < 0.2), ratio


def test_cli_on_rendered_stereo_images(tmp_path):
    from jaxcal.cli import main

    K = np.array([[520.0, 522.0, 320.0, 240.0, -0.20, 0.08, 0.001, -0.0005],
                  [515.0, 516.0, 325.0, 236.0, -0.18, 0.07, -0.001, 0.0005]])
    ext = stereo_extrinsics(0.1, 2.0)
    board = Board()
    sim = simulate_rig("OPENCV", K, [(640, 480)] * 2, ext, board, num_frames=12, seed=2,
                       distance_m=(0.45, 0.7), min_points=54, noise_px=0.0)
    for c, name in enumerate(("left", "right")):
        (tmp_path / name).mkdir()
        rays = pixel_rays("OPENCV", K[c], 640, 480)
        for f in range(12):
            R = ext[0][c] @ sim.rig_from_board_R[f]
            t = ext[0][c] @ sim.rig_from_board_t[f] + ext[1][c]
            cv2.imwrite(str(tmp_path / name / f"{name}{f:02d}.png"), render_board(rays, 640, 480, R, t, board))
    out = tmp_path / "out"
    rc = main(["calibrate-rig", "--camera", "left", str(tmp_path / "left" / "left*.png"), "--camera",
               "right", str(tmp_path / "right"), "--pattern", "chessboard", "--inner-corners", "9x6",
               "--square", "0.025", "--engine", "dense", "--out", str(out)])
    assert rc == 0
    d = json.loads((out / "rig.json").read_text())
    b_true = np.linalg.norm(ext[0][1].T @ ext[1][1])
    assert abs(d["baseline_m"] - b_true) < 1e-3, (d["baseline_m"], b_true)
    assert d["rms_px"] < 0.3 and d["epipolar_rms_px"] < 0.3
    assert abs(d["ranging"]["error_percent"]) < 1.0
    assert d["frames_used"] == 12
    for f in ("stereo_opencv.yml", "camchain.yaml", "camera_info_left.yaml", "camera_info_right.yaml",
              "colmap_rig_config.json", "report.md", "epipolar_histogram.png"):
        assert (out / f).is_file(), f
    assert len(list((out / "Rectified").glob("*.png"))) == 5
