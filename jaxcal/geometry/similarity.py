"""Least-squares similarity (Sim3) between two point sets (NumPy, host side)."""

from __future__ import annotations

import numpy as np


def umeyama(src, dst) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity dst ~ s R src + t minimising sum |dst_k - (s R src_k + t)|^2 (Umeyama 1991).

    Args:
        src, dst: (n, 3) corresponding points, n >= 3, not all on one line.
    Returns:
        (s, R, t): scale (float), rotation (3, 3) with det +1 (a reflection is never returned),
        translation (3,).
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(xd.T @ xs / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var = np.mean(np.sum(xs**2, 1))
    s = float(np.trace(np.diag(S) @ D) / var)
    return s, R, mu_d - s * R @ mu_s
