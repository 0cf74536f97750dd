"""jaxcal's calibration.json: the writers (`calibration_dict`, from a calibration result;
`calibration_dict_from_params`, from a model and its parameters, e.g. self-calibrated in a bundle
adjustment) and the reader (`load_calibration`, `calibration_arrays`, `apply_calibration` onto a
bundle problem).

The file holds model, width, height, params and sigma (name -> value, the model's order in
param_names), covariance (p x p, that order) and correlation, pixel_origin ("opencv": the centre
of the top-left pixel is (0, 0); COLMAP problems use (0.5, 0.5), so cx, cy move by +0.5 when a
calibration is applied to them), plus diagnostics (rms_px, per_image, validation, warnings).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..camera import get_model, shift_pixel_origin
from .opencv import opencv_distortion

PIXEL_ORIGIN = "opencv"
PIXEL_ORIGIN_NOTE = ("OpenCV convention: the centre of the top-left pixel is (0, 0). For COLMAP "
                     "(centre at (0.5, 0.5)) add 0.5 to cx, cy: jaxcal.camera.shift_pixel_origin"
                     "(model, params, +0.5).")
RMS_CONVENTION = "sqrt(sum |r|^2 / n_points) over 2-D points, as cv2.calibrateCamera"
SIGMA_CONVENTION = ("sigma0^2 = sum r^2 / (2 n_points - n_free), n_free = free intrinsics + 6 per "
                    "view; Cov = sigma0^2 (J^T J)^-1 (as cv2.calibrateCameraExtended)")


# ----------------------------------------------------------------------------- writer


def software_versions() -> dict:
    """{"jaxcal", "jax"[, "opencv"]} versions, recorded in every calibration file."""
    import jax

    from .. import __version__

    out = {"jaxcal": __version__, "jax": jax.__version__}
    try:
        import cv2

        out["opencv"] = cv2.__version__
    except ImportError:  # pragma: no cover
        pass
    return out


def camera_matrix(result) -> np.ndarray:
    """The 3x3 pinhole matrix K of a `jaxcal.calib.CalibrationResult` (OpenCV pixel origin)."""
    fx, fy, cx, cy = result.pinhole()
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def calibration_dict(result, sensor_size_mm=None) -> dict:
    """The calibration.json content of a `jaxcal.calib.CalibrationResult`. Contract keys: model,
    width, height, params, sigma, rms_px, per_image; plus covariance / correlation (order
    `param_names`), pixel_origin. With `sensor_size_mm` (w, h) also the focal length in mm."""
    m = get_model(result.model)
    names = list(m.param_names)
    d = {
        "model": m.name,
        "width": result.width,
        "height": result.height,
        "param_names": names,
        "params": {n: float(v) for n, v in zip(names, result.params)},
        "sigma": {n: float(v) for n, v in zip(names, result.sigma)},
        "fixed": list(result.fixed),
        "covariance": result.covariance.tolist(),
        "correlation": result.correlation.tolist(),
        "t_stat": {n: float(v) for n, v in zip(names, result.t_stat)},
        "pixel_origin": PIXEL_ORIGIN,
        "pixel_origin_note": PIXEL_ORIGIN_NOTE,
        "params_colmap_origin": {n: float(v) for n, v in
                                 zip(names, shift_pixel_origin(m, result.params, 0.5))},
        "camera_matrix": camera_matrix(result).tolist(),
        "rms_px": result.rms_px,
        "rms_convention": RMS_CONVENTION,
        "sigma0_px": result.sigma0,
        "sigma_convention": SIGMA_CONVENTION,
        "num_views_used": len(result.used_views()),
        "num_points_used": int(sum(len(v.pixels) for v in result.used_views())),
        "per_image": result.per_image,
        "warnings": result.warnings,
        "validation": result.validation,
        "initial_params": {n: float(v) for n, v in zip(names, result.initial_params)},
        "solver": {"engine": result.engine, "iterations": result.iterations,
                   "termination": result.termination, "solve_time_s": result.solve_time_s,
                   "compile_time_s": result.compile_time_s},
        "date": result.date,
        "software": software_versions(),
    }
    dist = opencv_distortion(m, result.params)
    if dist is not None:
        d["opencv"] = {"kind": dist[0], "dist_coeffs": dist[1].tolist()}
    if result.board is not None:
        b = result.board
        d["board"] = {"pattern": b.pattern, "cols": b.cols, "rows": b.rows, "square_m": b.square_m,
                      "marker_m": b.marker_m, "dictionary": b.dictionary}
    if sensor_size_mm is not None:
        sw, sh = sensor_size_mm
        fx, fy, _, _ = result.pinhole()
        d["sensor_size_mm"] = [float(sw), float(sh)]
        d["focal_mm"] = {"fx": fx * sw / result.width, "fy": fy * sh / result.height}
        fxi, fyi = m.index(m.focal_names[0]), m.index(m.focal_names[-1])
        d["focal_mm_sigma"] = {"fx": float(result.sigma[fxi]) * sw / result.width,
                               "fy": float(result.sigma[fyi]) * sh / result.height}
    return d


def write_calibration(path, calibration: dict) -> Path:
    """Write a calibration.json dict (`calibration_dict`) to `path` atomically; returns the path."""
    from .._fileio import atomic_write_json

    path = Path(path)
    atomic_write_json(path, calibration)
    return path


# ----------------------------------------------------------------------------- reader


def load_calibration(path: str | Path) -> dict:
    """A jaxcal calibration.json: dict with model, width, height, params/sigma (name -> value),
    optional covariance (p x p, model order) or correlation, pixel_origin (default "opencv");
    "_path" records where it came from. Raises ValueError (one line, naming the file and what
    is wrong) for a missing or malformed file."""
    path = Path(path)
    try:
        calib = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"--calibration {path} does not exist.") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"--calibration {path}:{e.lineno}: not valid JSON ({e.msg}).") from None
    if not isinstance(calib, dict):
        raise ValueError(f"--calibration {path}: expected a JSON object with keys model, width, height, params, sigma.")
    missing = [k for k in ("model", "params") if k not in calib]
    if missing:
        raise ValueError(f"--calibration {path}: missing key(s) {missing}; expected model, width, height, params, sigma.")
    try:
        model = get_model(calib["model"])
    except ValueError as e:
        raise ValueError(f"--calibration {path}: {e}") from None
    params = calib["params"]
    if not isinstance(params, dict) or set(params) != set(model.param_names):
        got = sorted(params) if isinstance(params, dict) else type(params).__name__
        raise ValueError(f"--calibration {path}: 'params' must map every {model.name} parameter "
                         f"{list(model.param_names)} to a value, got {got}.")
    calib["_path"] = str(path)
    return calib


def calibration_arrays(calib: dict):
    """(mean (p,), cov (p, p), sigma (p,)) of a loaded calibration in model order; sigma 0 or
    missing means held fixed."""
    model = get_model(calib["model"])
    names = model.param_names
    mean = np.array([float(calib["params"][n]) for n in names])
    sig_in = calib.get("sigma") or {}
    sigma = np.array([float(sig_in.get(n, 0.0) or 0.0) for n in names])
    if "covariance" in calib and calib["covariance"] is not None:
        cov = np.asarray(calib["covariance"], dtype=np.float64)
    else:
        corr = np.asarray(calib.get("correlation", np.eye(len(names))), dtype=np.float64)
        if corr.shape != (len(names), len(names)):
            corr = np.eye(len(names))
        cov = corr * np.outer(sigma, sigma)
    if cov.shape != (len(names), len(names)) or not np.all(np.isfinite(cov)) or not np.all(np.isfinite(mean)):
        raise ValueError(f"--calibration {calib['_path']}: covariance must be a finite {len(names)}x{len(names)} "
                         f"matrix in the order {list(names)}, got shape {cov.shape}.")
    return mean, cov, sigma


def apply_calibration(problem, calib: dict, mode: str):
    """(problem, refine_intrinsics): every intrinsic group of `problem` set to the calibration,
    held fixed (mode "fixed", refine ()) or under its prior (mode "prior": mean, covariance;
    the parameters with sigma > 0 are refined). The calibration's pixel origin is moved to the
    problem's. Raises ValueError when model or image size do not match."""
    if calib["model"] != problem.model:
        hint = (" BAL files always use the Snavely 'BAL' model (f, k1, k2), so a calibration cannot "
                "apply to them; use it with a COLMAP model whose cameras are "
                f"{calib['model']!r}." if problem.model == "BAL" else
                " Convert the calibration or read the model with matching cameras.")
        raise ValueError(f"--calibration {calib['_path']}: its camera model {calib['model']!r} differs from "
                         f"the problem's model {problem.model!r}.{hint}")
    if problem.camera_sizes is not None and calib.get("width") and calib.get("height"):
        sizes = np.asarray(problem.camera_sizes)
        bad = np.flatnonzero((sizes[:, 0] != calib["width"]) | (sizes[:, 1] != calib["height"]))
        if bad.size:
            c = int(bad[0])
            raise ValueError(f"--calibration {calib['_path']}: calibrated for {calib['width']}x{calib['height']} px "
                             f"but camera {c} is {sizes[c, 0]}x{sizes[c, 1]} px; rescale the calibration first.")
    mean, cov, sigma = calibration_arrays(calib)
    # calibration.json is in OpenCV's pixel origin unless it says otherwise; COLMAP problems
    # keep COLMAP's (top-left pixel centre at 0.5, 0.5).
    src = calib.get("pixel_origin", PIXEL_ORIGIN)
    dst = problem.meta.get("pixel_origin", "colmap")
    shift = {("opencv", "colmap"): 0.5, ("colmap", "opencv"): -0.5}.get((src, dst), 0.0)
    mean = shift_pixel_origin(problem.model, mean, shift)
    n_cam = problem.num_cameras
    intr = np.tile(mean, (n_cam, 1))
    if mode == "fixed":
        return problem.replace(intrinsics=intr), ()
    free = tuple(n for n, s in zip(get_model(problem.model).param_names, sigma) if s > 0)
    if not free:
        raise ValueError(f"--calibration {calib['_path']}: --calibration-mode prior needs 'sigma' values > 0; "
                         f"use --calibration-mode fixed to hold the intrinsics.")
    keep = sigma > 0
    cov = np.where(np.outer(keep, keep), cov, 0.0)
    return problem.replace(intrinsics=intr, intrinsic_prior_mean=intr.copy(),
                           intrinsic_prior_cov=np.tile(cov, (n_cam, 1, 1))), free


# ----------------------------------------------------------------------------- from parameters


def calibration_dict_from_params(model, width, height, params, *, pixel_origin="colmap", sigma=None,
                                 covariance=None, rms_px=None, source="", notes=()) -> dict:
    """The calibration.json content of a camera given by its parameters (e.g. self-calibrated
    in a bundle adjustment), readable by `load_calibration` / `apply_calibration`.

    Args:
        model: registered model name; params: (p,) in its `param_names` order, in the pixel
            convention `pixel_origin` ("colmap": top-left pixel centre at (0.5, 0.5), as a
            COLMAP BundleProblem; "opencv": at (0, 0)).
        sigma: (p,) standard deviations; covariance: (p, p) in the same order. NaN or 0 marks a
            held parameter: it is written as sigma 0 (the file's "held fixed") with a zero
            covariance row and column, and listed under "fixed". Without sigma, the square root
            of the covariance diagonal; with neither, every parameter is held.
        rms_px: reprojection RMS of the adjustment; source: where the values come from;
            notes: free-text lines recorded in the file.

    The file is written in its own convention, pixel_origin "opencv": cx, cy move by -0.5 from
    COLMAP's (the covariance does not change under the shift).

    Raises:
        ValueError: unknown model or pixel_origin, wrong shapes, non-finite params.
    """
    from .opencv import opencv_from_params

    m = get_model(model)
    names = list(m.param_names)
    p = np.asarray(params, dtype=np.float64)
    m.check_params(p)
    if p.shape != (m.num_params,) or not np.all(np.isfinite(p)):
        raise ValueError(f"calibration_dict_from_params(params=...) must be {m.num_params} finite values "
                         f"ordered {names}, got {p.tolist()}.")
    if int(width) <= 0 or int(height) <= 0:
        raise ValueError(f"calibration_dict_from_params(width=..., height=...) must be positive, got "
                         f"{width}x{height}.")
    shift = {"colmap": -0.5, "opencv": 0.0}.get(pixel_origin)
    if shift is None:
        raise ValueError(f"calibration_dict_from_params(pixel_origin={pixel_origin!r}): use 'colmap' "
                         f"or 'opencv'.")
    cov = None
    if covariance is not None:
        cov = np.array(covariance, dtype=np.float64)
        if cov.shape != (len(names), len(names)):
            raise ValueError(f"calibration_dict_from_params(covariance=...) must be {len(names)}x{len(names)} "
                             f"ordered {names}, got shape {cov.shape}.")
    if sigma is not None:
        sig = np.array(sigma, dtype=np.float64).reshape(-1)
        if sig.shape != (len(names),):
            raise ValueError(f"calibration_dict_from_params(sigma=...) must have {len(names)} values ordered "
                             f"{names}, got shape {np.shape(sigma)}.")
    elif cov is not None:
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    else:
        sig = np.zeros(len(names))
    held = ~np.isfinite(sig) | (sig <= 0)
    sig = np.where(held, 0.0, sig)
    out_p = shift_pixel_origin(m, p, shift) if shift else p
    d = {
        "model": m.name,
        "width": int(width),
        "height": int(height),
        "param_names": names,
        "params": {n: float(v) for n, v in zip(names, out_p)},
        "sigma": {n: float(v) for n, v in zip(names, sig)},
        "fixed": [n for n, h in zip(names, held) if h],
    }
    if cov is not None:
        keep = ~held
        cov = np.where(np.outer(keep, keep) & np.isfinite(cov), cov, 0.0)
        s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            corr = np.where(np.outer(s, s) > 0, cov / np.outer(s, s), 0.0)
        np.fill_diagonal(corr, 1.0)
        d["covariance"] = cov.tolist()
        d["correlation"] = corr.tolist()
    d.update({
        "pixel_origin": PIXEL_ORIGIN,
        "pixel_origin_note": PIXEL_ORIGIN_NOTE,
        "params_colmap_origin": {n: float(v) for n, v in
                                 zip(names, shift_pixel_origin(m, out_p, 0.5))},
    })
    try:
        K, dist, fisheye = opencv_from_params(m.name, out_p, pixel_origin="opencv")
    except ValueError:
        pass
    else:
        d["camera_matrix"] = K.tolist()
        d["opencv"] = {"kind": "fisheye" if fisheye else "pinhole", "dist_coeffs": dist.tolist()}
    d.update({
        "rms_px": None if rms_px is None else float(rms_px),
        "per_image": [],
        "source": str(source),
        "notes": [str(n) for n in notes],
        "date": _now_iso(),
        "software": software_versions(),
    })
    return d


def _now_iso() -> str:
    import datetime

    return datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()
