"""Writers for a CalibrationResult: jaxcal's calibration.json (`jaxcal.io.calibration`, where its
reader is too), OpenCV FileStorage YAML, ROS camera_info YAML, a COLMAP cameras.txt line and a
Metashape-style calibration XML.

Pixel origin: the result is in OpenCV's convention (top-left pixel centre at (0, 0)); the JSON,
OpenCV and ROS files keep it. The COLMAP line and the Metashape XML use a corner origin (pixel
centre at (0.5, 0.5)): cx, cy + 0.5 via `jaxcal.camera.shift_pixel_origin`; Metashape's cx, cy
are further offsets from the image centre (w/2, h/2).

OpenCV distCoeffs order (k1, k2, p1, p2[, k3[, k4, k5, k6]]) differs from COLMAP's parameter
order for FULL_OPENCV; the mapping is `jaxcal.io.opencv.opencv_distortion`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..camera import get_model, shift_pixel_origin
from ..io.calibration import (PIXEL_ORIGIN, PIXEL_ORIGIN_NOTE, RMS_CONVENTION, calibration_dict,
                              camera_matrix, software_versions, write_calibration)
from ..io.exports import metashape_xml_text_from_params, opencv_yaml_text_from_params
from ..io.opencv import opencv_distortion
from . import plots as cp
from .calibrate import CalibrationResult


def opencv_yaml_text(result: CalibrationResult) -> str | None:
    """OpenCV FileStorage YAML (camera_matrix, distortion_coefficients, image size, RMS, per-view
    errors, extrinsics as rvec|tvec rows) readable by cv2.FileStorage; None if no equivalent.
    The shared writer is `jaxcal.io.exports.opencv_yaml_text_from_params`."""
    import cv2

    used = result.used_views()
    ext = []
    for v in used:
        rvec, _ = cv2.Rodrigues(v.rotation)
        ext.append(np.concatenate([rvec.ravel(), v.translation]))
    extra = [("calibration_time", result.date), ("nframes", len(used)),
             ("per_view_reprojection_errors", np.array([v.rms_px for v in used]).reshape(-1, 1)),
             ("extrinsic_parameters", np.array(ext))]
    try:
        return opencv_yaml_text_from_params(result.model, result.width, result.height, result.params,
                                            pixel_origin=PIXEL_ORIGIN, rms_px=float(result.rms_px),
                                            extra=extra)
    except ValueError:
        return None


def ros_yaml_text(result: CalibrationResult, camera_name: str = "camera") -> str | None:
    """ROS sensor_msgs/CameraInfo calibration YAML (camera_calibration_parsers format)."""
    dist = opencv_distortion(result.model, result.params)
    if dist is None:
        return None
    kind, D = dist
    model = {"fisheye": "equidistant"}.get(kind, "rational_polynomial" if len(D) == 8 else "plumb_bob")
    K = camera_matrix(result)
    P = np.hstack([K, np.zeros((3, 1))])

    def mat(a, rows, cols):
        vals = ", ".join(f"{x:.12g}" for x in np.asarray(a).ravel())
        return f"\n  rows: {rows}\n  cols: {cols}\n  data: [{vals}]"

    return (f"image_width: {result.width}\nimage_height: {result.height}\n"
            f"camera_name: {camera_name}\n"
            f"camera_matrix:{mat(K, 3, 3)}\n"
            f"distortion_model: {model}\n"
            f"distortion_coefficients:{mat(D, 1, len(D))}\n"
            f"rectification_matrix:{mat(np.eye(3), 3, 3)}\n"
            f"projection_matrix:{mat(P, 3, 4)}\n")


def colmap_camera_line(result: CalibrationResult, camera_id: int = 1) -> str:
    """`CAMERA_ID MODEL WIDTH HEIGHT PARAMS...` as in COLMAP's cameras.txt, principal point
    moved to COLMAP's pixel origin (+0.5 px)."""
    p = shift_pixel_origin(result.model, result.params, 0.5)
    return f"{camera_id} {result.model} {result.width} {result.height} " + " ".join(f"{x:.17g}" for x in p)


def metashape_xml_text(result: CalibrationResult) -> str | None:
    """Agisoft Metashape calibration XML (frame or fisheye projection): f = fy, b1 = fx - fy,
    cx, cy = offsets (px) of the principal point from the image centre in the corner-origin
    convention, K1..K4, and P1 = OpenCV p2, P2 = OpenCV p1 (Metashape's decentering terms are
    swapped relative to OpenCV's). None when the model has no Metashape equivalent. The shared
    writer is `jaxcal.io.exports.metashape_xml_text_from_params`."""
    try:
        return metashape_xml_text_from_params(result.model, result.width, result.height,
                                              result.params, pixel_origin=PIXEL_ORIGIN,
                                              date=result.date)
    except ValueError:
        return None


def ocamcalib_file_text(result: CalibrationResult) -> str | None:
    """OCamCalib's calib_results.txt for an OCAM result (jaxcal.io.ocamcalib), else None."""
    if get_model(result.model).name != "OCAM":
        return None
    from ..io.ocamcalib import ocamcalib_text

    return ocamcalib_text(result.params, result.width, result.height)


def write_calibration_files(result: CalibrationResult, out_dir: str | os.PathLike,
                            sensor_size_mm=None) -> dict[str, Path]:
    """Write calibration.json, calibration_opencv.yml (cv2.omnidir's layout for MEI),
    camera_info.yaml (ROS), colmap_cameras.txt, calibration_metashape.xml and, for OCAM,
    OCamCalib's calib_results.txt (each but the JSON when the model maps); returns {kind: path}."""
    from .._fileio import atomic_write_text

    out = Path(out_dir)
    written = {"json": write_calibration(out / "calibration.json", calibration_dict(result, sensor_size_mm))}
    for kind, fname, text in (
        ("opencv", "calibration_opencv.yml", opencv_yaml_text(result)),
        ("ros", "camera_info.yaml", ros_yaml_text(result)),
        ("colmap", "colmap_cameras.txt",
         "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, "
         "PARAMS[]\n# principal point in COLMAP's pixel origin (OpenCV's + 0.5 px)\n"
         + colmap_camera_line(result) + "\n"),
        ("metashape", "calibration_metashape.xml", metashape_xml_text(result)),
        ("ocamcalib", "calib_results.txt", ocamcalib_file_text(result)),
    ):
        if text is not None:
            atomic_write_text(out / fname, text)
            written[kind] = out / fname
    return written


# ----------------------------------------------------------------------------- images, report

_img_from_cam_jit = None


def _project_pixels(model, params, points_cam) -> np.ndarray:
    global _img_from_cam_jit
    import jax

    from ..camera import img_from_cam

    if _img_from_cam_jit is None:
        _img_from_cam_jit = jax.jit(img_from_cam, static_argnums=0)
    uv, valid = _img_from_cam_jit(get_model(model), np.asarray(params, np.float64),
                                  np.asarray(points_cam, np.float64))
    uv = np.array(uv)
    uv[~np.asarray(valid)] = np.nan
    return uv


def undistortion_maps(result: CalibrationResult, focal_scale: float | None = None):
    """(map_x, map_y, K_new) for cv2.remap: each pixel of an ideal pinhole image with K_new
    (same principal point, focal x `focal_scale`; default 1, or 0.5 for fisheye models) looks
    up the distorted image through the jaxcal model."""
    from .calibrate import is_wide_model

    scale = focal_scale if focal_scale is not None else (0.5 if is_wide_model(result.model) else 1.0)
    fx, fy, cx, cy = result.pinhole()
    K = np.array([[fx * scale, 0, cx], [0, fy * scale, cy], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(result.width, dtype=np.float64),
                       np.arange(result.height, dtype=np.float64))
    rays = np.stack([(u - cx) / K[0, 0], (v - cy) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    uv = _project_pixels(result.model, result.params, rays).reshape(result.height, result.width, 2)
    uv = np.where(np.isfinite(uv), uv, -1.0)
    return uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32), K


def write_images(result: CalibrationResult, detections, image_paths, out_dir) -> None:
    """Corners/ (detections drawn), Poses/ (board axes and reprojected corners), Undistorted/."""
    import cv2

    out = Path(out_dir)
    for sub in ("Corners", "Poses", "Undistorted"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    by_name = {v.image: v for v in result.views}
    map_x, map_y, _ = undistortion_maps(result)
    axis_len = 3 * (result.board.square_m if result.board is not None else 0.025)
    for det, path in zip(detections, image_paths):
        img = cv2.imread(os.fspath(path), cv2.IMREAD_COLOR)
        if img is None:
            continue
        name = Path(path).name
        stem = Path(name).stem + ".png"
        v = by_name.get(det.image)
        corners = img.copy()
        if det.found:
            grid = (result.board is not None and result.board.pattern != "charuco"
                    and det.num_points == result.board.num_points)
            if grid:
                cv2.drawChessboardCorners(corners, (result.board.cols, result.board.rows),
                                          det.pixels.astype(np.float32).reshape(-1, 1, 2), True)
            else:
                for x, y in det.pixels:
                    cv2.circle(corners, (int(round(x)), int(round(y))), 3, (0, 255, 0), 1)
        else:
            cv2.putText(corners, "pattern not found", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                        (0, 0, 255), 2)
        _imwrite(out / "Corners" / stem, corners)
        if v is not None:
            poses = img.copy()
            pts = np.array([[0, 0, 0], [axis_len, 0, 0], [0, axis_len, 0], [0, 0, -axis_len]])
            cam = pts @ v.rotation.T + v.translation
            uv = _project_pixels(result.model, result.params, cam)
            o = uv[0]
            for k, color in ((1, (0, 0, 255)), (2, (0, 255, 0)), (3, (255, 0, 0))):
                if np.all(np.isfinite(uv[[0, k]])):
                    cv2.line(poses, tuple(int(round(c)) for c in o), tuple(int(round(c)) for c in uv[k]),
                             color, 2)
            proj = v.pixels + v.residuals
            for (x, y), (px, py) in zip(v.pixels, proj):
                cv2.circle(poses, (int(round(px)), int(round(py))), 2, (0, 255, 255), -1)
            cv2.putText(poses, f"RMS {v.rms_px:.3f} px{' OUTLIER' if v.outlier else ''}", (10, 25),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 255) if v.outlier else (0, 200, 0), 2)
            _imwrite(out / "Poses" / stem, poses)
        und = cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        _imwrite(out / "Undistorted" / stem, und)


def _imwrite(path: Path, img) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise ValueError(f"could not encode {path}")
    from .._fileio import atomic_write_bytes

    atomic_write_bytes(path, buf.tobytes())


def write_plots(result: CalibrationResult, out_dir) -> dict[str, Path]:
    """allcorners.png, residuals.png, distortion.png, error_histogram.png, per_image_rms.png."""
    out = Path(out_dir)
    files = {"coverage": out / "allcorners.png", "residuals": out / "residuals.png",
             "distortion": out / "distortion.png", "histogram": out / "error_histogram.png",
             "per_image": out / "per_image_rms.png"}
    cp.plot_coverage(result, files["coverage"])
    cp.plot_residual_vectors(result, files["residuals"])
    cp.plot_distortion_field(result, files["distortion"])
    cp.plot_error_histogram(result, files["histogram"])
    cp.plot_per_image_rms(result, files["per_image"])
    return files


def report_markdown(result: CalibrationResult, sensor_size_mm=None) -> str:
    """report.md: parameters with sigma and t, correlations > 0.9, per-image RMS, validation,
    warnings and the figures."""
    m = get_model(result.model)
    lines = [f"# Calibration report ({result.model}, {result.width}x{result.height} px)", "",
             f"- date: {result.date}; jaxcal engine `{result.engine}`, {result.iterations} iterations, "
             f"{result.termination}",
             f"- views used: {len(result.used_views())} of {len(result.per_image)} images; "
             f"RMS {result.rms_px:.4f} px ({RMS_CONVENTION}); sigma0 {result.sigma0:.4f} px",
             f"- pixel origin: {PIXEL_ORIGIN_NOTE}", ""]
    if result.board is not None:
        lines.insert(2, f"- target: {result.board.describe()}")
    lines += ["| parameter | value | sigma | t | fixed |", "|---|---|---|---|---|"]
    for n, v, s, t in zip(m.param_names, result.params, result.sigma, result.t_stat):
        lines.append(f"| {n} | {v:.8g} | {s:.3g} | {t:.1f} | {'yes' if n in result.fixed else ''} |")
    if sensor_size_mm is not None:
        fx, fy, _, _ = result.pinhole()
        lines += ["", f"Focal length: {fx * sensor_size_mm[0] / result.width:.4f} mm (x), "
                      f"{fy * sensor_size_mm[1] / result.height:.4f} mm (y) for a "
                      f"{sensor_size_mm[0]}x{sensor_size_mm[1]} mm sensor."]
    corr = result.correlation
    high = [(m.param_names[i], m.param_names[j], corr[i, j]) for i in range(len(corr))
            for j in range(i + 1, len(corr)) if abs(corr[i, j]) > 0.9]
    if high:
        lines += ["", "High correlations: " + ", ".join(f"{a}-{b} {c:+.3f}" for a, b, c in high)]
    lines += ["", "## Per image", "", "| image | RMS (px) | used | note |", "|---|---|---|---|"]
    for p in result.per_image:
        rms = "-" if p["rms_px"] is None else f"{p['rms_px']:.4f}"
        lines.append(f"| {p['image']} | {rms} | {'yes' if p['used'] else 'no'} | {p['note']} |")
    val = result.validation
    lines += ["", "## Validation", ""]
    if "holdout" in val:
        h = val["holdout"]
        lines.append(f"- {h['k']}-fold hold-out: train RMS {h['train_rms_px']:.4f} px, test RMS "
                     f"{h['test_rms_px']:.4f} px (ratio {h['ratio']:.2f}"
                     f"{', OVERFITTING' if h['overfitting'] else ''})")
    if "straightness" in val:
        s = val["straightness"]
        lines.append(f"- line straightness (RMS distance of corners to fitted board lines): raw "
                     f"{s['raw_rms_px']:.3f} px, undistorted {s['undistorted_rms_px']:.3f} px")
    lines += ["", "## Warnings", ""] + ([f"- {w}" for w in result.warnings] or ["- none"])
    lines += ["", "## Figures", "", "![coverage](allcorners.png)", "![residuals](residuals.png)",
              "![distortion](distortion.png)", "![histogram](error_histogram.png)",
              "![per-image RMS](per_image_rms.png)", ""]
    return "\n".join(lines)


def write_outputs(result: CalibrationResult, out_dir, detections=None, image_paths=None,
                  sensor_size_mm=None, images: bool = True, scale_to=None) -> dict[str, Path]:
    """Everything `jaxcal calibrate` writes into `out_dir`; with `scale_to` (w, h) also
    calibration_WxH.json for that resolution of the same sensor (`scaled_calibration_dict`)."""
    from .._fileio import atomic_write_text

    out = Path(out_dir)
    files = write_calibration_files(result, out, sensor_size_mm)
    files.update(write_plots(result, out))
    if images and detections is not None and image_paths is not None:
        write_images(result, detections, image_paths, out)
    atomic_write_text(out / "report.md", report_markdown(result, sensor_size_mm))
    files["report"] = out / "report.md"
    if scale_to:
        files["scaled"] = write_calibration(out / f"calibration_{scale_to[0]}x{scale_to[1]}.json",
                                            scaled_calibration_dict(result, scale_to))
    return files


def scaled_calibration_dict(result: CalibrationResult, to_size) -> dict:
    """calibration.json content for another resolution of the same sensor
    (`jaxcal.calib.scale_to_resolution`; covariance propagated through the linear map)."""
    from .calibrate import scale_to_resolution

    m = get_model(result.model)
    w2, h2 = int(to_size[0]), int(to_size[1])
    p2 = scale_to_resolution(m, result.params, (result.width, result.height), (w2, h2))
    # the map is affine per parameter: its slope is the scale of focal / principal point terms
    S = np.diag(scale_to_resolution(m, np.ones(m.num_params), (1, 1), (w2 / result.width, h2 / result.height))
                - scale_to_resolution(m, np.zeros(m.num_params), (1, 1), (w2 / result.width, h2 / result.height)))
    cov = S @ result.covariance @ S.T
    names = list(m.param_names)
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    return {"model": m.name, "width": w2, "height": h2, "param_names": names,
            "params": {n: float(v) for n, v in zip(names, p2)},
            "sigma": {n: float(v) for n, v in zip(names, sig)}, "covariance": cov.tolist(),
            "fixed": list(result.fixed), "pixel_origin": PIXEL_ORIGIN,
            "pixel_origin_note": PIXEL_ORIGIN_NOTE,
            "scaled_from": {"width": result.width, "height": result.height},
            "rms_px": result.rms_px * float(np.sqrt(w2 * h2 / (result.width * result.height))),
            "per_image": [], "date": result.date, "software": software_versions()}
