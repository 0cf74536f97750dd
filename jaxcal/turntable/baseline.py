"""The circle-fit + PCA baseline of Niu et al. (rotation axis from the corners' circles).

1. Each position's board pose by PnP (`cv2.solvePnP` on the undistorted, normalised corners
   of the fixed calibration: IPPE for the planar board, then Levenberg-Marquardt).
2. Each board corner, moved through the positions, draws a circle about the axis in the camera
   frame: its 3-D positions R_k p + t_k are fitted by a plane (SVD; the normal is the
   singular vector of the smallest singular value) and, in that plane, a circle (algebraic
   Kasa fit, then the geometric fit: Gauss-Newton on |x - c| - r).
3. The circle centres lie on the axis: a line by PCA (direction: the first principal
   component; point: their centroid). When the centres do not spread along a line (a board
   normal to the axis: every corner at one height), the direction is the mean of the circle
   planes' normals instead (`direction_source`).

Sign convention (shared with the adjustment, `adjust.py`): the direction is the one about
which the stage turns right-handedly from one position to the next in file order, or, given
encoder angles, about which those angles increase right-handedly. `point_m` is the point of
the axis closest to the camera centre.

Too little of the circle (positions spanning less than `min_span_deg`, default 30 deg) makes
the circles and so the axis undetermined: ValueError; below 90 deg a warning.
"""

from __future__ import annotations

import dataclasses

import numpy as np

MIN_SPAN_DEG = 30.0
WARN_SPAN_DEG = 90.0


@dataclasses.dataclass
class BaselineResult:
    """The circle + PCA axis (camera frame) and what it was built from."""

    direction: np.ndarray  # (3,) unit
    point_m: np.ndarray  # (3,) point of the axis closest to the camera centre
    direction_source: str  # "centres" (PCA line) or "normals" (mean circle-plane normal)
    centres: np.ndarray  # (n_corner, 3) circle centres
    radii_m: np.ndarray  # (n_corner,)
    normals: np.ndarray  # (n_corner, 3) circle-plane normals (oriented along direction)
    circle_rms_m: np.ndarray  # (n_corner,) RMS of the 3-D positions off their circle
    rotation: np.ndarray  # (K, 3, 3) cam_from_board per position (PnP)
    translation: np.ndarray  # (K, 3)
    angle_deg: np.ndarray  # (K,) PnP angle of each position about the axis, from position 0
    span_deg: float  # smallest arc holding every position's angle
    warnings: list[str]


def _normalised(model, params, pixels) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted z = 1 image coordinates of `pixels` (n, 2) and which are valid."""
    from ..camera import cam_ray_from_img

    rays, ok = cam_ray_from_img(model, np.asarray(params, np.float64), np.asarray(pixels, np.float64))
    rays, ok = np.asarray(rays), np.asarray(ok) & (np.asarray(rays)[:, 2] > 1e-6)
    z = np.where(ok, rays[:, 2], 1.0)
    return rays[:, :2] / z[:, None], ok


def board_poses(model, params, views) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_board (R (K, 3, 3), t (K, 3)) of every view by PnP on the undistorted corners."""
    import cv2

    Rs, ts = [], []
    for i, v in enumerate(views):
        xy, ok = _normalised(model, params, v.pixels)
        obj = np.asarray(v.object_points, np.float64)[ok]
        if ok.sum() < 4:
            raise ValueError(f"view {i} ({v.image}): {int(ok.sum())} usable corners; PnP needs 4.")
        img = xy[ok].reshape(-1, 1, 2)
        K = np.eye(3)
        found, rv, tv = cv2.solvePnP(obj.reshape(-1, 1, 3), img, K, None, flags=cv2.SOLVEPNP_IPPE)
        if not found:
            found, rv, tv = cv2.solvePnP(obj.reshape(-1, 1, 3), img, K, None)
        if not found:
            raise ValueError(f"view {i} ({v.image}): PnP found no board pose.")
        rv, tv = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), img, K, None, rv, tv)
        Rs.append(cv2.Rodrigues(rv)[0])
        ts.append(tv.ravel())
    return np.asarray(Rs), np.asarray(ts)


def fit_circle_3d(points) -> tuple[np.ndarray, float, np.ndarray, float]:
    """(centre (3,), radius, unit normal (3,), rms off the circle) of points (n >= 3, 3):
    plane by SVD, then the circle in the plane, algebraic (Kasa) then geometric (Gauss-Newton)."""
    P = np.asarray(points, np.float64)
    m = P.mean(0)
    _, _, Vt = np.linalg.svd(P - m)
    e1, e2, n = Vt
    uv = np.stack([(P - m) @ e1, (P - m) @ e2], 1)
    A = np.column_stack([2 * uv, np.ones(len(uv))])
    a, b, c = np.linalg.lstsq(A, (uv**2).sum(1), rcond=None)[0]
    x = np.array([a, b, np.sqrt(max(c + a * a + b * b, 0.0))])
    for _ in range(20):  # geometric fit: rows |uv - (a, b)| - r
        d = uv - x[:2]
        rho = np.linalg.norm(d, axis=1)
        r = rho - x[2]
        J = np.column_stack([-d / rho[:, None], -np.ones(len(uv))])
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        x = x + step
        if np.linalg.norm(step) <= 1e-14 * max(1.0, abs(x[2])):
            break
    centre = m + x[0] * e1 + x[1] * e2
    d3 = P - centre
    along = d3 @ n
    radial = np.linalg.norm(d3 - along[:, None] * n, axis=1) - x[2]
    return centre, float(x[2]), n, float(np.sqrt(np.mean(radial**2 + along**2)))


def _angles_about(direction, R) -> np.ndarray:
    """Signed angle (rad) of each R[k] R[0]^T about `direction`."""
    out = []
    for Rk in R:
        Q = Rk @ R[0].T
        w = np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])
        out.append(np.arctan2(0.5 * w @ direction, 0.5 * (np.trace(Q) - 1)))
    return np.asarray(out)


def arc_span_deg(angle_deg) -> float:
    """Smallest arc (deg) that holds every angle (360 minus the largest gap between them)."""
    a = np.sort(np.mod(np.asarray(angle_deg, np.float64), 360.0))
    if len(a) < 2:
        return 0.0
    gaps = np.diff(np.concatenate([a, a[:1] + 360.0]))
    return float(360.0 - gaps.max())


def wrap_deg(a):
    return (np.asarray(a, np.float64) + 180.0) % 360.0 - 180.0


def check_span(span_deg: float, what: str, min_span_deg: float = MIN_SPAN_DEG) -> list[str]:
    """ValueError below `min_span_deg`; a warning (returned) below 90 deg."""
    if span_deg < min_span_deg:
        raise ValueError(f"the positions span only {span_deg:.1f} deg of the circle ({what}); the "
                         f"axis needs at least {min_span_deg:g} deg: add positions further round "
                         f"the stage.")
    if span_deg < WARN_SPAN_DEG:
        return [f"the positions span only {span_deg:.1f} deg of the circle ({what}): the axis is "
                f"weakly determined; more than {WARN_SPAN_DEG:g} deg is better."]
    return []


def circle_pca_axis(model, params, views, angle_deg=None, *,
                    min_span_deg: float = MIN_SPAN_DEG) -> BaselineResult:
    """The baseline axis from corner views of a board on the stage (camera frame).

    Args:
        model, params: the camera's calibration (OpenCV pixel origin), held fixed.
        views: K >= 3 views with `pixels` (n, 2), `object_points` (n, 3) and `point_ids` (n,)
            (`jaxcal.calib.corners_io.CornerView`); corners are matched by `point_ids`.
        angle_deg: optional (K,) encoder angles; they set the direction's sign (see module
            docstring) and the span check.
    Returns:
        BaselineResult.
    Raises:
        ValueError: fewer than 3 views, too few corners seen in 3 views, too small a span.
    """
    K = len(views)
    if K < 3:
        raise ValueError(f"{K} positions: a rotation axis needs at least 3 (better 8 or more).")
    R, t = board_poses(model, params, views)
    ids = np.unique(np.concatenate([np.asarray(v.point_ids) for v in views]))
    centres, radii, normals, rms = [], [], [], []
    for pid in ids:
        pts = []
        for v, Rk, tk in zip(views, R, t):
            j = np.flatnonzero(np.asarray(v.point_ids) == pid)
            if j.size:
                pts.append(Rk @ np.asarray(v.object_points, np.float64)[j[0]] + tk)
        if len(pts) >= 3:
            c, r, n, e = fit_circle_3d(pts)
            centres.append(c)
            radii.append(r)
            normals.append(n)
            rms.append(e)
    if len(centres) < 2:
        raise ValueError("fewer than 2 board corners are seen in 3 or more positions: the circle "
                         "fit needs each corner in at least 3.")
    centres, normals = np.asarray(centres), np.asarray(normals)
    mc = centres.mean(0)
    _, s, Vt = np.linalg.svd(centres - mc)
    normals = normals * np.sign(normals @ normals[0])[:, None]
    if len(s) > 1 and s[0] > 10.0 * s[1]:
        d, source = Vt[0], "centres"
    else:
        d, source = normals.mean(0), "normals"
    d = d / np.linalg.norm(d)
    theta = _angles_about(d, R)
    # sign: the stage turns right-handedly about d (file order), or as the encoder angles do
    if angle_deg is not None:
        enc = np.radians(np.asarray(angle_deg, np.float64))
        sense = np.sum(np.sin(theta) * np.sin(enc - enc[0]))
    else:
        sense = np.sum(np.sin(np.diff(np.unwrap(theta))))
    if sense < 0:
        d, theta, normals = -d, -theta, -normals
    warnings = []
    span = arc_span_deg(np.degrees(theta))
    warnings += check_span(span, "from the board poses", min_span_deg)
    if angle_deg is not None:
        warnings += check_span(arc_span_deg(angle_deg), "from the encoder angles", min_span_deg)
    point = mc - (mc @ d) * d
    return BaselineResult(direction=d, point_m=point, direction_source=source, centres=centres,
                          radii_m=np.asarray(radii), normals=normals, circle_rms_m=np.asarray(rms),
                          rotation=R, translation=t, angle_deg=np.degrees(theta), span_deg=span,
                          warnings=warnings)
