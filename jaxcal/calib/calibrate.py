"""Planar-target calibration: detections -> Zhang / PnP initialisation -> jaxcal refinement
-> validation (per-image RMS and outliers, k-fold hold-out, line straightness, warnings).

Conventions
* Pixels and intrinsics are in OpenCV's convention: the centre of the top-left pixel is (0, 0)
  (`PIXEL_ORIGIN`). COLMAP's puts it at (0.5, 0.5): add 0.5 to cx, cy
  (`jaxcal.camera.shift_pixel_origin(model, params, +0.5)`).
* Poses are cam_from_board: p_cam = R p_board + t, board coordinates in metres.
* RMS values are OpenCV's: sqrt(sum |r|^2 / n_points) over 2-D points (not per coordinate).
* Posterior sigmas follow OpenCV's calibrateCameraExtended: sigma0^2 = sum r^2 /
  (2 n_points - n_free), n_free = free intrinsics + 6 per view; Cov = sigma0^2 (J^T J)^-1.
"""

from __future__ import annotations

import dataclasses
import datetime

import numpy as np

from ..runtime.x64 import require_x64
from ..camera import get_model
from ..io.calibration import PIXEL_ORIGIN as PIXEL_ORIGIN
from . import zhang
from ._refine import Refined, refine, unproject
from .checkerboard import Board, Detection, _touches_edge, detect_images

OUTLIER_FACTOR = 2.0


def is_wide_model(model) -> bool:
    """Fisheye-type models (unit rays or a FISHEYE name) get the fisheye initialisation."""
    m = get_model(model)
    return m.ray_kind == "unit" or "FISHEYE" in m.name


@dataclasses.dataclass
class ViewResult:
    image: str
    pixels: np.ndarray  # (n, 2) observed, OpenCV convention
    point_ids: np.ndarray  # (n,)
    object_points: np.ndarray  # (n, 3) board, m
    residuals: np.ndarray  # (n, 2) projected - observed, px
    rotation: np.ndarray  # (3, 3) cam_from_board
    translation: np.ndarray  # (3,)
    rms_px: float
    used: bool = True
    outlier: bool = False
    touches_edge: bool = False
    holdout_fold: int = -1


@dataclasses.dataclass
class CalibrationResult:
    """A calibration with its evidence. `params`/`sigma`/`covariance` follow
    `param_names`; fixed parameters have sigma 0 and zero covariance rows."""

    model: str
    width: int
    height: int
    param_names: tuple[str, ...]
    params: np.ndarray
    sigma: np.ndarray
    covariance: np.ndarray
    fixed: tuple[str, ...]
    rms_px: float
    sigma0: float
    views: list[ViewResult]
    per_image: list[dict]
    warnings: list[str]
    validation: dict
    initial_params: np.ndarray
    engine: str
    iterations: int
    termination: str
    solve_time_s: float
    compile_time_s: float
    board: Board | None = None
    date: str = ""
    pixel_origin: str = PIXEL_ORIGIN

    def param(self, name: str) -> float:
        return float(self.params[get_model(self.model).index(name)])

    @property
    def correlation(self) -> np.ndarray:
        s = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.covariance / np.outer(s, s)
        return np.where(np.outer(s, s) > 0, c, 0.0)

    @property
    def t_stat(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.sigma > 0, self.params / np.where(self.sigma > 0, self.sigma, 1), 0.0)

    def used_views(self) -> list[ViewResult]:
        return [v for v in self.views if v.used]

    def pinhole(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in px, OpenCV convention."""
        return pinhole_of(self.model, self.params)


def pinhole_of(model, params) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) from a model's focal and principal-point parameters."""
    m = get_model(model)
    p = np.asarray(params, np.float64)
    fx = p[m.index(m.focal_names[0])]
    fy = p[m.index(m.focal_names[-1])]
    cx, cy = (p[m.index(n)] for n in m.principal_point_names)
    return float(fx), float(fy), float(cx), float(cy)


# ----------------------------------------------------------------------------- initialisation


def _params_from_pinhole(model, width, height, fx, fy, cx, cy) -> np.ndarray:
    m = get_model(model)
    p = m.initial_params(width, height, 0.5 * (fx + fy))
    if len(m.focal_names) == 2:
        p[m.index(m.focal_names[0])], p[m.index(m.focal_names[1])] = fx, fy
    if len(m.principal_point_names) == 2:
        ix, iy = (m.index(n) for n in m.principal_point_names)
        if abs(p[ix] - width / 2) < 1 and abs(p[iy] - height / 2) < 1:  # absolute pixel coordinates
            p[ix], p[iy] = cx, cy
    return p


def _solve_pnp(object_points, image_points, K) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    ok, rvec, tvec = cv2.solvePnP(object_points.astype(np.float64), image_points.astype(np.float64),
                                  K, None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ValueError("cv2.solvePnP failed")
    R, _ = cv2.Rodrigues(rvec)
    return R, tvec.ravel()


def _normalized(model, params, pixels, min_z: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Points on the z = 1 plane and a mask of rays well in front (for PnP on wide lenses)."""
    m = get_model(model)
    ray = unproject(m, params, pixels)
    if ray.shape[-1] == 2:
        return ray, np.ones(len(ray), bool)
    ok = ray[:, 2] > min_z  # 0.3: within ~72 degrees of the axis, PnP on the plane stays conditioned
    z = np.where(ok, ray[:, 2], 1.0)
    return ray[:, :2] / z[:, None], ok


def _fisheye_focal(model, views, width, height) -> float:
    """Focal length (px) for an equidistant-like start: the value, on a grid around
    max(w, h) / pi (cv2.fisheye's start), whose unprojected board points are best explained by
    plane homographies."""
    m = get_model(model)
    f0 = max(width, height) / np.pi
    best, best_f = np.inf, f0
    for f in f0 * np.geomspace(0.4, 2.5, 25):
        with np.errstate(all="ignore"):  # a grid focal far off (MEI, OCAM) can give a degenerate H
            err = _homography_misfit(m, views, width, height, f)
        if err < best:
            best, best_f = err, f
    return best_f


def _homography_misfit(m, views, width, height, f) -> float:
    """How badly plane homographies explain the board points unprojected with focal `f` (px^2);
    nan where they cannot (never preferred)."""
    p = _params_from_pinhole(m, width, height, f, f, (width - 1) / 2, (height - 1) / 2)
    err = 0.0
    for v in views:
        xy, ok = _normalized(m, p, v.pixels)
        if ok.sum() < 6:
            err += 1e3
            continue
        H = zhang.homography(v.object_points[ok, :2], xy[ok], refine_steps=0)
        pred = zhang._apply_h(H, v.object_points[ok, :2])
        err += float(np.mean(np.sum((pred - xy[ok]) ** 2, 1))) * f * f
    return err


def initialise(model, views, width: int, height: int):
    """(params (num_params,), rotations (n, 3, 3), translations (n, 3)): Zhang's closed form
    (perspective models; principal point held at the centre if the full form is implausible)
    or a focal search (unit-ray models: fisheye; MEI from xi = 1, as cv2.omnidir starts; OCAM
    from its polynomial fitted to the equidistant lens), distortion zero, then cv2.solvePnP per
    view."""
    m = get_model(model)
    cx0, cy0 = (width - 1) / 2, (height - 1) / 2
    if is_wide_model(m):
        f = _fisheye_focal(m, views, width, height)
        params = _params_from_pinhole(m, width, height, f, f, cx0, cy0)
    else:
        Hs = [zhang.homography(v.object_points[:, :2], v.pixels) for v in views]
        try:
            K = zhang.intrinsics_from_homographies(Hs)
            fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
            # Few or weakly tilted views make the full form unstable (the principal point
            # wanders); then start as cv2.initCameraMatrix2D does, from the image centre.
            plausible = (abs(cx - cx0) < 0.15 * width and abs(cy - cy0) < 0.15 * height
                         and 0.9 < fx / fy < 1.1)
        except ValueError:
            plausible = False
        if not plausible:
            fx, fy = zhang.focal_from_homographies(Hs, cx0, cy0, aspect_ratio=1.0)
            cx, cy = cx0, cy0
        params = _params_from_pinhole(m, width, height, fx, fy, cx, cy)
    Rs, ts = [], []
    for v in views:
        xy, ok = _normalized(m, params, v.pixels)
        if ok.sum() < 6:  # board far off axis (fisheye): accept rays down to ~87 degrees
            xy, ok = _normalized(m, params, v.pixels, min_z=0.05)
        R, t = _solve_pnp(v.object_points[ok], xy[ok], np.eye(3))
        Rs.append(R)
        ts.append(t)
    return params, np.array(Rs), np.array(ts)


# ----------------------------------------------------------------------------- core solve


def _free_mask(model, fix) -> np.ndarray:
    m = get_model(model)
    free = np.ones(m.num_params, bool)
    for name in fix:
        free[m.index(name)] = False
    return free


def _stack(views):
    obj = np.concatenate([v.object_points for v in views])
    pix = np.concatenate([v.pixels for v in views])
    img = np.concatenate([np.full(len(v.pixels), i) for i, v in enumerate(views)])
    return obj, pix, img


def _rms(res) -> float:
    return float(np.sqrt(np.sum(res * res) / max(len(res), 1)))


def _solve(model, views, params0, R0, t0, free, engine, *, weights=None, covariance=True,
           size=None) -> Refined:
    obj, pix, img = _stack(views)
    w = None if weights is None else np.concatenate(
        [np.full(len(v.pixels), wv) for v, wv in zip(views, weights)])
    return refine(engine, model, params0, R0, t0, obj, img, pix, free=free, weights=w,
                  covariance=covariance, image_names=[v.image for v in views], size=size)


def resect(model, params, views, R0, t0) -> Refined:
    """Poses only (intrinsics fixed): per-view resection by the dense engine, for residuals of
    views that did not take part in estimating `params`."""
    m = get_model(model)
    return _solve(m, views, params, R0, t0, np.zeros(m.num_params, bool), "dense", covariance=False)


# One parameter of these models is a gauge freedom of a planar-target calibration: OCAM's affine
# c, d, e absorbs a roll of the camera frame about its axis (A R(alpha) is again of the form
# f [[1, e], [d, c]]), so holding e (or d) at its start removes it.
GAUGE = {"OCAM": (("d", "e"), "e", "a roll of the camera frame about its axis is absorbed by the "
                                   "affine c, d, e")}


def _gauge_fix(model, fix, log) -> tuple[str, ...]:
    """The parameter held to remove `model`'s gauge freedom, unless `fix` already holds one."""
    entry = GAUGE.get(model.name)
    if entry is None or any(n in fix for n in entry[0]):
        return ()
    log(f"{model.name}: {entry[1]} held at its start ({entry[2]}; pass --fix {entry[0][0]} to hold "
        f"{entry[0][0]} instead)")
    return (entry[1],)


def calibrate_views(views, width: int, height: int, *, model="OPENCV", fix=(), engine="auto",
                    board: Board | None = None, reject_outliers: bool = False, holdout: int = 0,
                    image_names=None, log=None) -> CalibrationResult:
    """Calibrate from detections (`Detection`-like objects with `image`, `pixels` (n, 2) in
    OpenCV's convention, `point_ids`, `object_points` (n, 3) or a `board`).

    Args:
        views: detections; those with `found=False` are listed in `per_image` as unused.
        width, height: image size in px.
        model: camera-model name (jaxcal registry), e.g. "OPENCV", "OPENCV_FISHEYE".
        fix: parameter names held at their initial value (0 for distortion), e.g. ("k3",).
        engine: "auto" or "ba" (jaxcal.ba.solve), or "dense" (the calib module's own LM).
        reject_outliers: drop views with RMS > 2x the median and recalibrate.
        holdout: k for k-fold hold-out validation (0: off; 2 <= k <= number of views).
        image_names: all image names in input order (for `per_image`); default from views.

    Raises:
        ValueError: fewer than 3 usable views (names the count and suggests checking
        --inner-corners), unknown model or parameter names in `fix`.
    """
    require_x64()
    m = get_model(model)
    log = log or (lambda s: None)
    fix = tuple(fix) + _gauge_fix(m, fix, log)
    free = _free_mask(m, fix)
    found = []
    skipped: dict[str, str] = {}
    for v in views:
        if not getattr(v, "found", True):
            if getattr(v, "message", "").startswith("cannot read"):
                skipped[v.image] = v.message
            continue
        obj = getattr(v, "object_points", None)
        if obj is None:
            if board is None:
                raise ValueError("calibrate_views needs object_points on each view or a board.")
            obj = board.object_points()[v.point_ids]
        obj = np.asarray(obj, np.float64)
        if len(obj) < 6 or np.linalg.matrix_rank(obj[:, :2] - obj[:, :2].mean(0), tol=1e-9) < 2:
            log(f"{v.image}: {len(obj)} board points, too few or all on one line, skipped")
            skipped[v.image] = "too few or collinear board points, skipped"
            continue
        found.append(ViewResult(v.image, np.asarray(v.pixels, np.float64), np.asarray(v.point_ids),
                                np.asarray(obj, np.float64), np.zeros((0, 2)), np.eye(3), np.zeros(3),
                                np.nan, touches_edge=bool(getattr(v, "touches_edge", False)) or
                                _touches_edge(np.asarray(v.pixels), width, height, 0.02 * min(width, height))))
    names = list(image_names) if image_names is not None else [v.image for v in views]
    if len(found) < 3:
        hint = ("check --inner-corners (OpenCV counts inner corners, e.g. 9x6 for a 10x7-square "
                "board), --pattern and the images") if board is None or board.pattern != "charuco" else \
               "check --squares/--marker/--dictionary and the images"
        raise ValueError(f"Only {len(found)} of {len(names)} images show the calibration target; at "
                         f"least 3 views are needed: {hint}.")
    params0, R0, t0 = initialise(m, found, width, height)
    res = _solve(m, found, params0, R0, t0, free, engine, size=(width, height))
    _store(found, res)
    used = list(found)
    med = float(np.median([v.rms_px for v in found]))
    for v in found:
        v.outlier = bool(v.rms_px > OUTLIER_FACTOR * med)
    if reject_outliers and any(v.outlier for v in found):
        used = [v for v in found if not v.outlier]
        if len(used) < 3:
            raise ValueError("Rejecting outlier views would leave fewer than 3 views; add images or "
                             "calibrate without --reject-outliers.")
        log("rejected as outliers (RMS > 2x median): " + ", ".join(v.image for v in found if v.outlier))
        idx = [found.index(v) for v in used]
        res = _solve(m, used, res.params, res.rotation[idx], res.translation[idx], free, engine,
                     size=(width, height))
        for v in found:
            v.used = not v.outlier
        _store(used, res)
        # residuals of the rejected views under the final intrinsics
        rej = [v for v in found if v.outlier]
        rr = resect(m, res.params, rej, np.array([v.rotation for v in rej]),
                    np.array([v.translation for v in rej]))
        _store(rej, rr)
    all_res = np.concatenate([v.residuals for v in used])
    cov = res.covariance if res.covariance is not None else np.zeros((m.num_params, m.num_params))
    sigma = np.sqrt(np.clip(np.diag(cov), 0, None))
    result = CalibrationResult(
        model=m.name, width=int(width), height=int(height), param_names=m.param_names,
        params=res.params, sigma=sigma, covariance=cov, fixed=fix, rms_px=_rms(all_res),
        sigma0=res.sigma0, views=found, per_image=[], warnings=[], validation={},
        initial_params=params0, engine=res.engine, iterations=res.iterations,
        termination=res.termination, solve_time_s=res.solve_time_s,
        compile_time_s=res.compile_time_s, board=board,
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
    if holdout:
        result.validation["holdout"] = holdout_validation(result, holdout, engine)
    if board is not None:
        result.validation["straightness"] = line_straightness(result, board)
    result.per_image = _per_image(result, names, skipped)
    result.warnings = diagnose(result)
    for w in result.warnings:
        log("warning: " + w)
    return result


def _store(views, res: Refined) -> None:
    k = 0
    for i, v in enumerate(views):
        n = len(v.pixels)
        v.residuals = res.residuals[k : k + n]
        v.rotation, v.translation = res.rotation[i], res.translation[i]
        v.rms_px = _rms(v.residuals)
        k += n


def _per_image(result: CalibrationResult, names, skipped=None) -> list[dict]:
    by_name = {v.image: v for v in result.views}
    out = []
    for name in names:
        v = by_name.get(name)
        if v is None:
            out.append({"image": name, "rms_px": None, "used": False, "found": False,
                        "outlier": False, "num_points": 0, "touches_edge": False,
                        "note": (skipped or {}).get(name, "pattern not found, skipped")})
            continue
        note = "outlier (RMS > 2x median)" if v.outlier else ""
        if v.outlier and not v.used:
            note += ", rejected"
        if v.touches_edge:
            note += ("; " if note else "") + "board touches the frame edge"
        out.append({"image": name, "rms_px": v.rms_px, "used": v.used, "found": True,
                    "outlier": v.outlier, "num_points": int(len(v.pixels)),
                    "touches_edge": v.touches_edge, "note": note})
    return out


# ----------------------------------------------------------------------------- validation


def holdout_validation(result: CalibrationResult, k: int, engine: str = "auto") -> dict:
    """k-fold hold-out: fold j = used views j, j+k, ...; intrinsics are estimated with the fold
    held out (its views stay in the problem with weight 0 and their poses held: masks in the
    solver's data, so no recompilation), then
    the held-out views are resected with those intrinsics fixed. Reports train and test RMS
    (px) per fold and overall, and `overfitting` when test RMS > 1.5x train RMS."""
    m = get_model(result.model)
    used = result.used_views()
    k = int(k)
    if k < 2 or k > len(used):
        raise ValueError(f"--holdout {k}: need 2 <= k <= number of used views ({len(used)}).")
    free = _free_mask(m, result.fixed)
    R = np.array([v.rotation for v in used])
    t = np.array([v.translation for v in used])
    folds = []
    train_sq = test_sq = 0.0
    n_train = n_test = 0
    for j in range(k):
        test = np.zeros(len(used), bool)
        test[j::k] = True
        wts = np.where(test, 0.0, 1.0)
        # covariance on: the same compiled solve as the main calibration (options are static)
        fit = _solve(m, used, result.params, R, t, free, engine, weights=wts, covariance=True,
                     size=(result.width, result.height))
        rs = resect(m, fit.params, used, fit.rotation, fit.translation)
        k0 = 0
        tr, te = [], []
        for i, v in enumerate(used):
            n = len(v.pixels)
            (te if test[i] else tr).append(rs.residuals[k0 : k0 + n])
            if test[i]:
                v.holdout_fold = j
            k0 += n
        tr, te = np.concatenate(tr), np.concatenate(te)
        folds.append({"fold": j, "test_images": [v.image for i, v in enumerate(used) if test[i]],
                      "train_rms_px": _rms(tr), "test_rms_px": _rms(te),
                      "params": dict(zip(m.param_names, map(float, fit.params)))})
        train_sq += float(np.sum(tr * tr))
        test_sq += float(np.sum(te * te))
        n_train += len(tr)
        n_test += len(te)
    train_rms, test_rms = np.sqrt(train_sq / n_train), np.sqrt(test_sq / n_test)
    return {"k": k, "train_rms_px": float(train_rms), "test_rms_px": float(test_rms),
            "ratio": float(test_rms / train_rms), "overfitting": bool(test_rms > 1.5 * train_rms),
            "folds": folds}


def undistort_pixels(model, params, pixels) -> np.ndarray:
    """Pixels of an ideal pinhole camera with the same fx, fy, cx, cy (OpenCV convention)."""
    m = get_model(model)
    xy, ok = _normalized(m, params, pixels)
    fx, fy, cx, cy = pinhole_of(m, params)
    out = np.stack([fx * xy[:, 0] + cx, fy * xy[:, 1] + cy], -1)
    out[~ok] = np.nan
    return out


def _line_rms(pixels, rows, cols, use_cols=True) -> float:
    sq, n = 0.0, 0
    groups = [rows] + ([cols] if use_cols else [])
    for lab in groups:
        for g in np.unique(lab):
            p = pixels[(lab == g) & np.all(np.isfinite(pixels), 1)]
            if len(p) < 3:
                continue
            c = p - p.mean(0)
            d = c @ np.linalg.svd(c, full_matrices=False)[2][-1]  # distance to the TLS line
            sq += float(d @ d)
            n += len(d)
    return float(np.sqrt(sq / n)) if n else float("nan")


def line_straightness(result: CalibrationResult, board: Board) -> dict:
    """RMS distance (px) of board corners to straight lines fitted to each board row and
    column, in the raw detections and after undistortion to the pinhole image (a good
    calibration makes the lines straight to about the corner noise)."""
    raw, und = [], []
    for v in result.used_views():
        rows, cols = board.grid_index(v.point_ids)
        use_cols = board.pattern != "acircles"
        raw.append(_line_rms(v.pixels, rows, cols, use_cols))
        und.append(_line_rms(undistort_pixels(result.model, result.params, v.pixels), rows, cols,
                             use_cols))
    raw, und = np.array(raw), np.array(und)
    return {"raw_rms_px": float(np.sqrt(np.nanmean(raw**2))),
            "undistorted_rms_px": float(np.sqrt(np.nanmean(und**2))),
            "per_image_undistorted_rms_px": [float(x) for x in und]}


def board_tilt_deg(rotation: np.ndarray) -> float:
    """Angle (deg) between the board normal and the optical axis."""
    return float(np.degrees(np.arccos(min(1.0, abs(float(rotation[2, 2]))))))


def coverage_grid(result: CalibrationResult, n: int = 3) -> np.ndarray:
    """(n, n) counts of used corners per frame cell (row-major from the top-left)."""
    pts = np.concatenate([v.pixels for v in result.used_views()])
    ix = np.clip((pts[:, 0] / result.width * n).astype(int), 0, n - 1)
    iy = np.clip((pts[:, 1] / result.height * n).astype(int), 0, n - 1)
    grid = np.zeros((n, n), int)
    np.add.at(grid, (iy, ix), 1)
    return grid


def diagnose(result: CalibrationResult) -> list[str]:
    """Warnings a calibration user must see."""
    m = get_model(result.model)
    out = []
    p = dict(zip(result.param_names, result.params))
    if "k1" in p and abs(p["k1"]) > 1:
        out.append(f"|k1| = {abs(p['k1']):.3g} > 1: implausible for a normal lens; check the model "
                   f"(--model OPENCV_FISHEYE for wide lenses) and the detections.")
    fx, fy, cx, cy = result.pinhole()
    dx, dy = cx - (result.width - 1) / 2, cy - (result.height - 1) / 2
    if abs(dx) > 0.1 * result.width or abs(dy) > 0.1 * result.height:
        out.append(f"principal point ({cx:.1f}, {cy:.1f}) px is far from the image centre "
                   f"(offset {dx:+.1f}, {dy:+.1f} px, > 10 % of the frame): weak geometry or a "
                   f"cropped sensor; tilt the board more or fix cx, cy.")
    tilts = [board_tilt_deg(v.rotation) for v in result.used_views()]
    if max(tilts) < 15:
        out.append(f"all boards are near fronto-parallel (max tilt {max(tilts):.1f} deg < 15): the "
                   f"focal length is weakly determined; add views tilted 30-45 deg.")
    grid = coverage_grid(result)
    names = [["top-left", "top", "top-right"], ["left", "centre", "right"],
             ["bottom-left", "bottom", "bottom-right"]]
    empty = [names[i][j] for i in range(3) for j in range(3) if grid[i, j] == 0]
    if empty:
        out.append(f"no corners in frame region(s) {', '.join(empty)}: distortion there is "
                   f"extrapolated; add views with the board in those regions.")
    out_views = [v.image for v in result.views if v.outlier]
    if out_views:
        out.append(f"outlier views (RMS > 2x median): {', '.join(out_views)}" +
                   ("" if any(not v.used for v in result.views) else " (pass --reject-outliers to drop them)"))
    ho = result.validation.get("holdout")
    if ho and ho["overfitting"]:
        out.append(f"hold-out test RMS {ho['test_rms_px']:.3f} px is {ho['ratio']:.2f}x the training "
                   f"RMS {ho['train_rms_px']:.3f} px: the model overfits; fix higher-order terms or add views.")
    if is_wide_model(m):
        edge = [v.image for v in result.used_views() if v.touches_edge]
        if edge:
            out.append(f"{len(edge)} view(s) touch the frame edge (fisheye: check those detections): "
                       f"{', '.join(edge[:6])}{' ...' if len(edge) > 6 else ''}")
    return out


# ----------------------------------------------------------------------------- helpers


def scale_to_resolution(model, params, from_size, to_size) -> np.ndarray:
    """Intrinsics for another resolution of the same sensor (OpenCV pixel convention).

    Focal lengths scale by the resize factor; the principal point scales about the pixel
    corner: c' = (c + 0.5) s - 0.5. Distortion (defined on normalised coordinates) is unchanged.
    Single-focal models need an isotropic resize.
    """
    m = get_model(model)
    p = np.array(params, np.float64, copy=True)
    sx, sy = to_size[0] / from_size[0], to_size[1] / from_size[1]
    if len(m.focal_names) == 1:
        if abs(sx - sy) > 1e-9 * max(sx, sy):
            raise ValueError(f"scale_to_resolution: model {m.name} has one focal length; resize "
                             f"{from_size} -> {to_size} is anisotropic ({sx:g} vs {sy:g}).")
        p[m.index(m.focal_names[0])] *= sx
    else:
        p[m.index(m.focal_names[0])] *= sx
        p[m.index(m.focal_names[1])] *= sy
    ix, iy = (m.index(n) for n in m.principal_point_names)
    p[ix] = (p[ix] + 0.5) * sx - 0.5
    p[iy] = (p[iy] + 0.5) * sy - 0.5
    return p


def calibrate_checkerboard(paths, board: Board, *, model="OPENCV", fix=(), engine="auto",
                           detector: str = "classic", reject_outliers: bool = False,
                           holdout: int = 0, log=print) -> tuple[CalibrationResult, list[Detection]]:
    """Detect `board` in image files and calibrate (see `calibrate_views`).
    Returns the result and every detection (for drawing)."""
    require_x64()
    dets = detect_images(paths, board, detector=detector, log=log)
    good = [d for d in dets if d.found]
    if not good:
        raise ValueError(f"The {board.pattern} pattern {board.cols}x{board.rows} was not found in "
                         f"any of the {len(dets)} images: check --inner-corners (inner corners, "
                         f"not squares) and --pattern.")
    w, h = good[0].width, good[0].height
    res = calibrate_views(dets, w, h, model=model, fix=fix, engine=engine, board=board,
                          reject_outliers=reject_outliers, holdout=holdout,
                          image_names=[d.image for d in dets], log=log)
    return res, dets
