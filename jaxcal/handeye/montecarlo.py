"""Monte Carlo of hand-eye calibration on simulated stations: the adjustment vs OpenCV's five
closed forms on the same noisy data, and the posterior sigma vs the spread of the estimates.

One geometry (X, Y, stations: `truth_seed`), `num_trials` noise draws (corners, robot poses).
Every trial has the same shapes, so the adjustment compiles once. The closed forms take the
same per-view resections the adjustment starts from (`HandEyeResult.closed_forms`); "best
closed form" means the best of cv2.calibrateHandEye's five by mean error (Shah and Li of
cv2.calibrateRobotWorldHandEye are listed too).
Errors of X: rotation |log(R_est R_true^T)| (deg), translation |t_est - t_true| (m).
"""

from __future__ import annotations

import time

import numpy as np

from ..geometry import so3
from .closed_form import ALL_METHODS, METHODS


def _errors(R, t, R_true, t_true):
    w = np.asarray(so3.log(np.asarray(R) @ np.asarray(R_true).T))
    return w, np.asarray(t) - t_true


def monte_carlo(num_trials: int = 50, num_stations: int = 12, *, truth_seed: int = 2,
                eye_to_hand: bool = False, noise_px: float = 0.5, robot_sigma_deg: float = 0.01,
                robot_sigma_m: float = 1e-4, log=None) -> dict:
    """Run the trials; returns a dict of arrays (see module docstring):
    ours_rot_deg / ours_trans_m (num_trials,), closed_rot_deg / closed_trans_m
    {method: (num_trials,)}, ours_err (num_trials, 12) signed errors of X, Y over BLOCK_LABELS,
    sigma (num_trials, 12) posterior sigmas, times_s (num_trials,), converged (num_trials,)."""
    from ..calib.corners_io import CornerSet, CornerView
    from .adjust import calibrate_handeye
    from .simulate import simulate_handeye

    log = log or (lambda *_: None)
    out = dict(ours_rot_deg=[], ours_trans_m=[], ours_err=[], sigma=[], times_s=[], converged=[],
               sigma0=[], closed_rot_deg={m: [] for m in ALL_METHODS},
               closed_trans_m={m: [] for m in ALL_METHODS}, start=[])
    for k in range(num_trials):
        s = simulate_handeye(num_stations, seed=1000 + k, truth_seed=truth_seed, eye_to_hand=eye_to_hand,
                             noise_px=noise_px, robot_sigma_deg=robot_sigma_deg, robot_sigma_m=robot_sigma_m)
        views = [CornerView(n, p, s.object_points, np.arange(len(p))) for n, p in zip(s.names, s.pixels)]
        cs = CornerSet("simulated", s.width, s.height, views)
        t0 = time.perf_counter()
        r = calibrate_handeye((s.robot_rotation, s.robot_translation), cs, (s.model, s.params),
                              eye_to_hand=eye_to_hand, robot_sigma=(robot_sigma_deg, robot_sigma_m),
                              throw=False)
        out["times_s"].append(time.perf_counter() - t0)
        out["converged"].append(r.converged)
        wx, tx = _errors(r.x_rotation, r.x_translation, s.x_rotation, s.x_translation)
        wy, ty = _errors(r.y_rotation, r.y_translation, s.y_rotation, s.y_translation)
        out["ours_err"].append(np.concatenate([wx, tx, wy, ty]))
        out["ours_rot_deg"].append(np.degrees(np.linalg.norm(wx)))
        out["ours_trans_m"].append(np.linalg.norm(tx))
        out["sigma"].append(r.sigma)
        out["sigma0"].append(r.sigma0)
        out["start"].append(r.start)
        for f in r.closed_forms:
            w, t = _errors(f.x_rotation, f.x_translation, s.x_rotation, s.x_translation)
            out["closed_rot_deg"][f.method].append(np.degrees(np.linalg.norm(w)))
            out["closed_trans_m"][f.method].append(np.linalg.norm(t))
        log(f"trial {k}: ours {out['ours_rot_deg'][-1]:.4f} deg {out['ours_trans_m'][-1] * 1000:.4f} mm "
            f"({out['times_s'][-1]:.2f} s)")
    for key in ("ours_rot_deg", "ours_trans_m", "ours_err", "sigma", "times_s", "converged", "sigma0"):
        out[key] = np.asarray(out[key])
    for key in ("closed_rot_deg", "closed_trans_m"):
        out[key] = {m: np.asarray(v) for m, v in out[key].items()}
    return out


def summarize(mc: dict) -> dict:
    """Means of the X errors (ours and each closed form), the best closed form per measure,
    ratios ours / best, and sigma vs spread: per component of X and Y the mean posterior sigma
    over the RMS error (1 = sigma matches the Monte Carlo spread), and per block (X, Y rotation,
    translation) the RMS of the 3 sigmas' norm over the RMS error norm (3 components pooled)."""
    from .adjust import BLOCK_LABELS

    cr = {m: float(np.mean(v)) for m, v in mc["closed_rot_deg"].items()}
    ct = {m: float(np.mean(v)) for m, v in mc["closed_trans_m"].items()}
    # the comparison users make: the five closed forms of cv2.calibrateHandEye (Shah and Li of
    # cv2.calibrateRobotWorldHandEye are reported beside them)
    best_r = min(METHODS, key=cr.get)
    best_t = min(METHODS, key=ct.get)
    err = mc["ours_err"]
    spread = np.sqrt(np.mean(err * err, axis=0))  # about the truth (bias included)
    sig = np.mean(mc["sigma"], axis=0)
    blocks = {}
    for name, sl in (("X.rotation", slice(0, 3)), ("X.translation", slice(3, 6)),
                     ("Y.rotation", slice(6, 9)), ("Y.translation", slice(9, 12))):
        blocks[name] = float(np.sqrt(np.mean(np.sum(mc["sigma"][:, sl] ** 2, 1)))
                             / np.sqrt(np.mean(np.sum(err[:, sl] ** 2, 1))))
    return dict(
        sigma_over_spread_blocks=blocks,
        num_trials=int(len(mc["ours_rot_deg"])), all_converged=bool(np.all(mc["converged"])),
        ours_mean_rot_deg=float(np.mean(mc["ours_rot_deg"])), ours_mean_trans_m=float(np.mean(mc["ours_trans_m"])),
        closed_mean_rot_deg=cr, closed_mean_trans_m=ct, best_closed_rot=best_r, best_closed_trans=best_t,
        ratio_rot=float(np.mean(mc["ours_rot_deg"]) / cr[best_r]),
        ratio_trans=float(np.mean(mc["ours_trans_m"]) / ct[best_t]),
        sigma_over_spread=dict(zip(BLOCK_LABELS, (sig / spread).tolist())),
        mean_sigma=dict(zip(BLOCK_LABELS, sig.tolist())), rms_error=dict(zip(BLOCK_LABELS, spread.tolist())),
        mean_sigma0=float(np.mean(mc["sigma0"])),
        median_time_s=float(np.median(mc["times_s"][1:])) if len(mc["times_s"]) > 1 else float("nan"),
        first_time_s=float(mc["times_s"][0]))
