"""Closed-form initialisation of a planar-target calibration (Zhang 2000).

Zhang, "A flexible new technique for camera calibration", IEEE PAMI 22(11), 2000: every view of
a plane gives a homography H = K [r1 r2 t] (up to scale); r1 . r2 = 0 and |r1| = |r2| give two
linear constraints on the image of the absolute conic B = K^-T K^-1 per view.

Pixel convention: whatever the pixels are in (OpenCV's detections: top-left pixel centre at
(0, 0)); K comes out in the same convention. Distortion is ignored (it is zero at this stage).
"""

from __future__ import annotations

import numpy as np


def _normalizer(pts: np.ndarray) -> np.ndarray:
    """Similarity T with T pts centred at 0 and RMS distance sqrt(2) (Hartley normalisation)."""
    c = pts.mean(0)
    d = np.sqrt(np.mean(np.sum((pts - c) ** 2, 1)))
    s = np.sqrt(2) / max(d, np.finfo(np.float64).tiny)
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def _apply_h(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = xy @ H[:, :2].T + H[:, 2]
    return p[:, :2] / p[:, 2:3]


def homography(board_xy: np.ndarray, pixels: np.ndarray, refine_steps: int = 10) -> np.ndarray:
    """H (3, 3), H[2, 2] = 1, with pixels ~ H [x, y, 1]: normalised DLT, then Gauss-Newton on
    the pixel reprojection error (what cv2.findHomography(method=0) does). Needs >= 4 points."""
    board_xy = np.asarray(board_xy, np.float64)[:, :2]
    pixels = np.asarray(pixels, np.float64)
    if len(board_xy) < 4:
        raise ValueError(f"homography needs at least 4 points, got {len(board_xy)}.")
    Ta, Tb = _normalizer(board_xy), _normalizer(pixels)
    a = board_xy @ Ta[:2, :2].T + Ta[:2, 2]
    b = pixels @ Tb[:2, :2].T + Tb[:2, 2]
    n = len(a)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = a, 1
    A[0::2, 6:8], A[0::2, 8] = -b[:, :1] * a, -b[:, 0]
    A[1::2, 3:5], A[1::2, 5] = a, 1
    A[1::2, 6:8], A[1::2, 8] = -b[:, 1:2] * a, -b[:, 1]
    Hn = np.linalg.svd(A)[2][-1].reshape(3, 3)
    H = np.linalg.solve(Tb, Hn @ Ta)
    H = H / H[2, 2]
    h = H.ravel()[:8].copy()
    for _ in range(refine_steps):
        Hc = np.append(h, 1.0).reshape(3, 3)
        w = board_xy @ Hc[2, :2] + Hc[2, 2]
        u = (board_xy @ Hc[0, :2] + Hc[0, 2]) / w
        v = (board_xy @ Hc[1, :2] + Hc[1, 2]) / w
        r = np.concatenate([u - pixels[:, 0], v - pixels[:, 1]])
        one = np.ones((n, 1))
        X = np.hstack([board_xy, one]) / w[:, None]
        J = np.zeros((2 * n, 8))
        J[:n, 0:3] = X
        J[:n, 6:8] = -(u[:, None] * X[:, :2])
        J[n:, 3:6] = X
        J[n:, 6:8] = -(v[:, None] * X[:, :2])
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        h = h + step
        if np.max(np.abs(step) / (np.abs(h) + 1e-12)) < 1e-12:
            break
    return np.append(h, 1.0).reshape(3, 3)


def _v(H: np.ndarray, i: int, j: int) -> np.ndarray:
    hi, hj = H[:, i], H[:, j]
    return np.array([hi[0] * hj[0], hi[0] * hj[1] + hi[1] * hj[0], hi[1] * hj[1],
                     hi[2] * hj[0] + hi[0] * hj[2], hi[2] * hj[1] + hi[1] * hj[2], hi[2] * hj[2]])


def intrinsics_from_homographies(homographies, *, zero_skew: bool = True) -> np.ndarray:
    """Zhang's closed form: K (3, 3) from >= 3 plane homographies (>= 2 with zero skew).

    Solves V b = 0 for b = (B11, B12, B22, B13, B23, B33) by SVD; with `zero_skew` the row
    (0, 1, 0, 0, 0, 0) forces B12 = 0. Raises ValueError when the views do not determine K
    (too few, or all parallel: B not positive definite).
    """
    Hs = [np.asarray(H, np.float64) / np.linalg.norm(H) for H in homographies]
    need = 2 if zero_skew else 3
    if len(Hs) < need:
        raise ValueError(f"Zhang's closed form needs at least {need} views, got {len(Hs)}.")
    rows = []
    for H in Hs:
        rows.append(_v(H, 0, 1))
        rows.append(_v(H, 0, 0) - _v(H, 1, 1))
    V = np.array(rows)
    if zero_skew:
        V = np.vstack([V, np.array([0, 1.0, 0, 0, 0, 0]) * np.linalg.norm(V, axis=1).max()])
    b = np.linalg.svd(V)[2][-1]
    B11, B12, B22, B13, B23, B33 = b
    if B11 < 0:  # b is defined up to sign; B must be positive definite
        B11, B12, B22, B13, B23, B33 = -b
    den = B11 * B22 - B12 * B12
    if not (B11 > 0 and den > 0):
        raise ValueError("Zhang's closed form failed: the views do not constrain the intrinsics "
                         "(boards all parallel to each other?). Tilt the board between views.")
    v0 = (B12 * B13 - B11 * B23) / den
    lam = B33 - (B13 * B13 + v0 * (B12 * B13 - B11 * B23)) / B11
    if not lam / B11 > 0 or not lam * B11 / den > 0:
        raise ValueError("Zhang's closed form failed (imaginary focal length): check the "
                         "detections and the board definition.")
    alpha = np.sqrt(lam / B11)
    beta = np.sqrt(lam * B11 / den)
    gamma = -B12 * alpha * alpha * beta / lam
    u0 = gamma * v0 / beta - B13 * alpha * alpha / lam
    return np.array([[alpha, gamma, u0], [0, beta, v0], [0, 0, 1.0]])


def focal_from_homographies(homographies, cx: float, cy: float,
                            aspect_ratio: float | None = 1.0) -> tuple[float, float]:
    """(fx, fy) with the principal point held at (cx, cy): the vanishing-point least squares
    that cv2.initCameraMatrix2D solves (two rows per view, each vector normalised). With
    `aspect_ratio` a number, fx = aspect_ratio * fy and the two estimates are averaged as
    OpenCV does; None estimates both freely."""
    rows, rhs = [], []
    T = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    for H in homographies:
        Hc = T @ np.asarray(H, np.float64)
        h, v = Hc[:, 0], Hc[:, 1]
        d1, d2 = (h + v) / 2, (h - v) / 2
        h, v, d1, d2 = (x / np.linalg.norm(x) for x in (h, v, d1, d2))
        rows += [[h[0] * v[0], h[1] * v[1]], [d1[0] * d2[0], d1[1] * d2[1]]]
        rhs += [-h[2] * v[2], -d1[2] * d2[2]]
    f = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    fx, fy = np.sqrt(np.abs(1 / f[0])), np.sqrt(np.abs(1 / f[1]))
    if aspect_ratio:
        tf = (fx + fy) / (aspect_ratio + 1)
        fx, fy = aspect_ratio * tf, tf
    return float(fx), float(fy)


def pose_from_homography(K: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_board rotation (3, 3) and translation (3,) from H = K [r1 r2 t], with the
    board in front of the camera (t_z > 0) and R projected onto SO(3)."""
    M = np.linalg.solve(K, H)
    s = 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    if M[2, 2] * s < 0:
        s = -s
    r1, r2, t = M[:, 0] * s, M[:, 1] * s, M[:, 2] * s
    U, _, Vt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], 1))
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return R, t
