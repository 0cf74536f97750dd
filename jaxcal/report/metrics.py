"""Accuracy metrics of a simulated adjustment (numbers only, numpy).

Dome convention: the check-point height errors dz = Z_est - Z_true are fitted by the
paraboloid dz = a + b x + c y + d (x^2 + y^2) (x, y relative to the block centre). The
centre-to-edge amplitude over a block of width D is  A = dz(centre) - dz(edge) = -d (D/2)^2:
A > 0 is a dome (centre too high relative to the edges), A < 0 a bowl. The dome law for a
k1 error dk1 (forward convention, normalised image coordinates) under near-vertical
parallel imaging is A = dk1 D^2 / (4 H): an over-estimated k1 (dk1 > 0) gives a dome. (It is
the earth-curvature correction read backwards: a sphere of radius R seen from height H
displaces image points radially by dx = -x^3 H / (2 R), i.e. dk1 = H / (2 R), and its
centre-to-edge sag is D^2 / (8 R).)
"""

from __future__ import annotations

import numpy as np


def predicted_dome_m(dk1: float, width_m: float, height_m: float) -> float:
    """Dome law: centre-to-edge height error dk1 * D^2 / (4 H) (m), > 0 for a dome."""
    return float(dk1) * width_m**2 / (4.0 * height_m)


def fit_paraboloid(xy, dz, centre=(0.0, 0.0)) -> dict[str, float]:
    """Least-squares fit dz = a + b x + c y + d (x^2 + y^2); returns a, b, c, d and rms_m of
    the fit residual. xy (n, 2) m, dz (n,) m; x, y are taken relative to `centre`."""
    xy = np.asarray(xy, float) - np.asarray(centre, float)
    dz = np.asarray(dz, float)
    if len(dz) < 5:
        raise ValueError(f"fit_paraboloid needs >= 5 points, got {len(dz)}.")
    A = np.column_stack([np.ones(len(dz)), xy[:, 0], xy[:, 1], (xy**2).sum(1)])
    coef, *_ = np.linalg.lstsq(A, dz, rcond=None)
    res = dz - A @ coef
    return {"a": float(coef[0]), "b": float(coef[1]), "c": float(coef[2]), "d": float(coef[3]),
            "rms_m": float(np.sqrt(np.mean(res**2)))}


def dome_amplitude_m(d: float, width_m: float) -> float:
    """Centre-to-edge amplitude -d (D/2)^2 (m) of a fitted paraboloid; > 0 dome, < 0 bowl."""
    return -float(d) * (width_m / 2.0) ** 2


def checkpoint_errors(est_xyz, true_xyz) -> dict[str, float]:
    """RMSE X, Y, Z, horizontal (xy = sqrt(mean(dx^2 + dy^2))), 3D, and mean Z error (m)."""
    e = np.asarray(est_xyz, float) - np.asarray(true_xyz, float)
    rms = np.sqrt(np.mean(e**2, axis=0))
    return {"x_rmse_m": float(rms[0]), "y_rmse_m": float(rms[1]), "z_rmse_m": float(rms[2]),
            "xy_rmse_m": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))),
            "xyz_rmse_m": float(np.sqrt(np.mean(np.sum(e**2, 1)))),
            "z_mean_m": float(np.mean(e[:, 2]))}


def correlation_from_cov(cov) -> np.ndarray:
    """Correlation matrix of a covariance (zero-variance rows give 0, diagonal 1)."""
    cov = np.asarray(cov, float)
    s = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = cov / np.outer(s, s)
    c = np.where(np.isfinite(c), c, 0.0)
    np.fill_diagonal(c, 1.0)
    return c


def dome_metrics(check_xyz_true, dz, width_m: float, height_m: float) -> dict[str, float]:
    """Paraboloid fit of check-point height errors: amplitude (m, signed), % of flying height,
    shape ("dome" / "bowl"), and the fit coefficients."""
    fit = fit_paraboloid(np.asarray(check_xyz_true)[:, :2], dz)
    amp = dome_amplitude_m(fit["d"], width_m)
    return {"dome_amplitude_m": amp, "dome_percent_of_height": 100.0 * amp / height_m,
            "dome_shape": "dome" if amp > 0 else "bowl", "paraboloid": fit}
