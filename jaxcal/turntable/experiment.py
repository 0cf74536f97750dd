"""Held-out evaluation on rendered sessions (tests and benchmarks/turntable.py).

A trial renders a session (`simulate_session`: 24 positions 15 deg apart), calibrates the axis
from 8 of them (every third: 0, 45, ..., 315 deg) by the adjustment and by the circle + PCA
baseline on the same corners, and evaluates both against the truth:
* axis-to-optical-axis angle error (deg): |angle(axis, camera z) - true angle|;
* direction error (deg, the angle between the adjusted and the true axis);
* the 16 held-out positions predicted from each axis, the board pose at position 0 and the
  positions' encoder angles: board-pose rotation error (deg, RMS over positions) and
  reprojection RMS of their observed corners (px).
"""

from __future__ import annotations

import numpy as np

from .adjust import calibrate_axis, line_angle_deg, predict_board_poses, heldout_rms_px
from .simulate import simulate_session

CALIB_IDX = np.arange(0, 24, 3)
HELDOUT_IDX = np.setdiff1d(np.arange(24), CALIB_IDX)
Z = np.array([0.0, 0.0, 1.0])


def _rot_err_deg(Ra, Rb) -> float:
    c = np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def run_trial(seed: int, *, noise_px: float = 0.15, encoder_noise_deg: float = 0.005,
              use_angles: bool = True, angle_sigma_deg: float = 0.01, session=None) -> dict:
    """One trial (see module docstring): dict of errors for "adjusted" and "baseline"."""
    s = session if session is not None else simulate_session(seed, noise_px=noise_px)
    rng = np.random.default_rng(10_000 + seed)
    enc = s.angle_deg + rng.normal(scale=encoder_noise_deg, size=s.angle_deg.shape)
    views = s.corner_views(CALIB_IDX)
    r = calibrate_axis(views, s.calibration(), enc[CALIB_IDX] if use_angles else None,
                       angle_sigma_deg=angle_sigma_deg)
    true_opt = line_angle_deg(s.direction, Z)
    held_views = s.corner_views(HELDOUT_IDX)
    held_angles = enc[HELDOUT_IDX] - enc[CALIB_IDX[0]]
    out = {"seed": seed, "sigma_direction_deg": r.sigma_direction_deg, "rms_px": r.rms_px,
           "sigma0": r.sigma0}
    b = r.baseline
    for name, d, p, R0, t0 in (("adjusted", r.direction, r.point_m, r.board0_R, r.board0_t),
                               ("baseline", b.direction, b.point_m, b.rotation[0], b.translation[0])):
        Rp, _ = predict_board_poses(d, p, R0, t0, held_angles)
        rot = [_rot_err_deg(Rk, Rt) for Rk, Rt in zip(Rp, s.cam_from_board_R[HELDOUT_IDX])]
        out[name] = {
            "optical_axis_angle_error_deg": abs(line_angle_deg(d, Z) - true_opt),
            "direction_error_deg": line_angle_deg(d, s.direction),
            "point_error_m": float(np.linalg.norm(p - s.point_m)),
            "heldout_rotation_rms_deg": float(np.sqrt(np.mean(np.square(rot)))),
            "heldout_rms_px": heldout_rms_px(s.model, s.params, d, p, R0, t0, held_views,
                                             held_angles),
        }
    return out


def summarize(trials) -> dict:
    """RMS (and max) over trials of each error, per method."""
    out = {}
    for m in ("adjusted", "baseline"):
        out[m] = {}
        for k in trials[0][m]:
            v = np.array([t[m][k] for t in trials])
            out[m][k] = {"rms": float(np.sqrt(np.mean(v**2))), "mean": float(np.mean(v)),
                         "max": float(np.max(v))}
    out["mean_sigma_direction_deg"] = float(np.mean([t["sigma_direction_deg"] for t in trials]))
    return out
