"""Exports of a camera given by its parameters (a self-calibrated bundle-adjustment block, or a
checkerboard calibration through `jaxcal.calib.outputs`) to other tools' formats, and point
clouds as PLY.

* `opencv_yaml_text_from_params`: cv2.FileStorage YAML (camera_matrix, distortion_coefficients).
* `metashape_xml_text_from_params`: Agisoft Metashape calibration XML.
* `odm_cameras_json`: OpenDroneMap / OpenSfM cameras.json ("brown" projection).
* `write_ply`: binary little-endian PLY of points (float64 x, y, z; optional uchar colours).
* `write_block_exports`: all of them plus jaxcal's calibration.json into ``out_dir/exports/``.

Input convention: ``params`` in the model's `param_names` order, pixel origin ``pixel_origin``
("colmap": the centre of the top-left pixel is (0.5, 0.5), as COLMAP and jaxcal bundle problems;
"opencv": (0, 0)). Each writer converts to its format's own convention, stated in its docstring.

Which model goes where (`SUPPORTED`): opencv.yaml takes every model with an OpenCV equivalent
(SIMPLE_PINHOLE .. OPENCV_FULL14, the OPENCV_FISHEYE family) plus BROWN (B2 = 0) and
METASHAPE_FRAME (b2 = k4 = 0); metashape_calibration.xml the pinhole models up to FULL_OPENCV /
OPENCV_FULL14 with coefficients beyond k3 zero, the OPENCV_FISHEYE family, BROWN and
METASHAPE_FRAME (skew included); cameras.json (OpenSfM "brown") the same pinhole models, BROWN
(B2 = 0) and METASHAPE_FRAME (b2 = k4 = 0).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..camera import get_model, shift_pixel_origin
from .opencv import opencv_from_params

SUPPORTED = ("opencv.yaml: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, "
             "OPENCV_FULL14, OPENCV_FISHEYE (+ SIMPLE_FISHEYE, FISHEYE, SIMPLE_RADIAL_FISHEYE, "
             "RADIAL_FISHEYE), BROWN (B2 = 0), METASHAPE_FRAME (b2 = k4 = 0); "
             "metashape_calibration.xml: the pinhole models up to FULL_OPENCV / OPENCV_FULL14 (nothing "
             "beyond k3), the "
             "OPENCV_FISHEYE family, BROWN, METASHAPE_FRAME; cameras.json (OpenSfM brown): the "
             "pinhole models up to FULL_OPENCV / OPENCV_FULL14 (nothing beyond k3), BROWN (B2 = 0), "
             "METASHAPE_FRAME (b2 = k4 = 0)")
"""Which export takes which camera model (quoted in every 'unsupported model' error)."""

_SHIFT_TO_COLMAP = {"colmap": 0.0, "opencv": 0.5}


def _to_colmap(where: str, model, params, pixel_origin: str):
    """(CameraModel, params in COLMAP's pixel origin as float64), checked."""
    m = get_model(model)
    p = np.asarray(params, dtype=np.float64)
    m.check_params(p)
    if p.ndim != 1 or not np.all(np.isfinite(p)):
        raise ValueError(f"{where}(params=...) must be {m.num_params} finite values ordered "
                         f"{list(m.param_names)}, got {p.tolist()}.")
    try:
        s = _SHIFT_TO_COLMAP[pixel_origin]
    except KeyError:
        raise ValueError(f"{where}(pixel_origin={pixel_origin!r}): use 'colmap' or 'opencv'.") from None
    return m, (shift_pixel_origin(m, p, s) if s else p)


def _check_size(where: str, m, p, width, height) -> tuple[int, int]:
    w, h = int(width), int(height)
    if w <= 0 or h <= 0 or w != width or h != height:
        raise ValueError(f"{where}(width=..., height=...) must be positive integers, got "
                         f"{width}x{height}.")
    sized = m.metadata_names == ("width", "height")
    if sized and (p[m.index("width")], p[m.index("height")]) != (w, h):
        raise ValueError(f"{where}: {m.name} params carry the image size {p[m.index('width')]:g}x"
                         f"{p[m.index('height')]:g} px but width, height are {w}x{h}.")
    return w, h


def _unsupported(where: str, m, why: str = "") -> ValueError:
    return ValueError(f"{where}: camera model {m.name!r}{why} has no equivalent in this format; "
                      f"supported: {SUPPORTED}.")


def brown_opencv_params(model, width, height, params, *, pixel_origin: str = "colmap") -> np.ndarray:
    """(fx, fy, cx, cy, k1, k2, p1, p2, k3): the exact Brown-Conrady (OpenCV 5-coefficient)
    equivalent of a camera, with OpenCV's pixel origin (top-left pixel centre at (0, 0)) and
    OpenCV's decentering order (p1 multiplies 2xy in x). BROWN and METASHAPE_FRAME swap
    P1/P2 back (their P1 is OpenCV's p2) and give fx = c + B1 (resp. f + b1), fy = c.

    Raises:
        ValueError: the model, or these values of it (FULL_OPENCV with k4..k6 != 0, BROWN with
            skew B2 != 0, METASHAPE_FRAME with b2 or k4 != 0), have no exact Brown equivalent.
    """
    where = "brown_opencv_params"
    m, p = _to_colmap(where, model, params, pixel_origin)
    w, h = _check_size(where, m, p, width, height)
    v = dict(zip(m.param_names, p))
    if m.name == "BROWN":
        if v["B2"] != 0:
            raise _unsupported(where, m, f" with skew B2 = {v['B2']:g}")
        out = [v["c"] + v["B1"], v["c"], v["xp"], v["yp"], v["K1"], v["K2"], v["P2"], v["P1"], v["K3"]]
    elif m.name == "METASHAPE_FRAME":
        if v["b2"] != 0 or v["k4"] != 0:
            raise _unsupported(where, m, f" with b2 = {v['b2']:g}, k4 = {v['k4']:g}")
        out = [v["f"] + v["b1"], v["f"], w / 2 + v["cx"], h / 2 + v["cy"], v["k1"], v["k2"],
               v["p2"], v["p1"], v["k3"]]
    else:
        try:
            K, dist, fisheye = opencv_from_params(m.name, p, pixel_origin="colmap")
        except ValueError:
            raise _unsupported(where, m) from None
        if fisheye:
            raise _unsupported(where, m, " (a fisheye projection)")
        if np.any(dist[5:] != 0):
            raise _unsupported(where, m, " with coefficients beyond k3 (k4.. rational/prism/tilt) != 0")
        d5 = np.zeros(5)
        d5[: min(5, dist.size)] = dist[:5]
        return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d5])  # K: OpenCV's pixel origin
    out = np.asarray(out, dtype=np.float64)
    out[2:4] -= 0.5  # COLMAP -> OpenCV pixel origin
    return out


def _opencv_equivalent(where, model, width, height, params, pixel_origin):
    """(K (3, 3), distCoeffs, fisheye) with OpenCV's pixel origin, or ValueError."""
    m, p = _to_colmap(where, model, params, pixel_origin)
    _check_size(where, m, p, width, height)
    if m.name in ("BROWN", "METASHAPE_FRAME"):
        try:
            fx, fy, cx, cy, k1, k2, p1, p2, k3 = brown_opencv_params(m.name, width, height, p)
        except ValueError as e:
            raise ValueError(str(e).replace("brown_opencv_params", where, 1)) from None
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array([k1, k2, p1, p2, k3]), False
    try:
        return opencv_from_params(m.name, p, pixel_origin="colmap")
    except ValueError:
        raise _unsupported(where, m) from None


# ----------------------------------------------------------------------------- OpenCV YAML


def opencv_yaml_text_from_params(model, width, height, params, pixel_origin="colmap", *,
                                 rms_px=None, extra=()) -> str:
    """OpenCV FileStorage YAML readable by cv2.FileStorage: image_width, image_height, model
    ("pinhole" | "fisheye"), jaxcal_model, pixel_origin ("opencv"), camera_matrix (3x3, OpenCV's
    pixel origin: cx, cy are COLMAP's - 0.5), distortion_coefficients (n x 1, OpenCV's order
    k1, k2, p1, p2, k3[, k4, k5, k6, ...]; fisheye k1..k4), avg_reprojection_error when `rms_px`
    is given, then the (key, value) pairs of `extra` (cv2.FileStorage.write values).

    Raises:
        ValueError: the model has no OpenCV equivalent (one line naming the supported models).
    """
    import cv2

    if get_model(model).name == "MEI":
        return _omnidir_yaml_text(model, width, height, params, pixel_origin, rms_px, extra)
    K, dist, fisheye = _opencv_equivalent("opencv_yaml_text_from_params", model, width, height,
                                          params, pixel_origin)
    fs = cv2.FileStorage(".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", int(width))
    fs.write("image_height", int(height))
    fs.write("model", "fisheye" if fisheye else "pinhole")
    fs.write("jaxcal_model", get_model(model).name)
    fs.write("pixel_origin", "opencv")
    fs.write("camera_matrix", np.asarray(K, np.float64))
    fs.write("distortion_coefficients", np.asarray(dist, np.float64).reshape(-1, 1))
    if rms_px is not None:
        fs.write("avg_reprojection_error", float(rms_px))
    for key, value in extra:
        fs.write(key, value)
    return fs.releaseAndGetString()


def _omnidir_yaml_text(model, width, height, params, pixel_origin, rms_px, extra) -> str:
    """MEI as cv2.omnidir's calibration sample saves it: camera_matrix (3x3, skew 0),
    distortion_coefficients (1x4: k1, k2, p1, p2), xi (1x1), model "omnidir"; OpenCV's pixel
    origin (cx, cy of a COLMAP-origin parameter vector minus 0.5)."""
    import cv2

    m, p = _to_colmap("opencv_yaml_text_from_params", model, params, pixel_origin)
    _check_size("opencv_yaml_text_from_params", m, p, width, height)
    xi, fx, fy, cx, cy, k1, k2, p1, p2 = (float(v) for v in p)
    K = np.array([[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]])
    fs = cv2.FileStorage(".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", int(width))
    fs.write("image_height", int(height))
    fs.write("model", "omnidir")
    fs.write("jaxcal_model", m.name)
    fs.write("pixel_origin", "opencv")
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([[k1, k2, p1, p2]]))
    fs.write("xi", np.array([[xi]]))
    if rms_px is not None:
        fs.write("avg_reprojection_error", float(rms_px))
    for key, value in extra:
        fs.write(key, value)
    return fs.releaseAndGetString()


# ----------------------------------------------------------------------------- Metashape XML


def metashape_xml_text_from_params(model, width, height, params, pixel_origin="colmap", *,
                                   date: str = "") -> str:
    """Agisoft Metashape calibration XML (<calibration> with projection frame | fisheye, width,
    height, f, cx, cy, b1[, b2], k1..k4, p1, p2[, date]).

    Metashape's convention (jaxcal.camera.metashape; Metashape User Manual, camera models):
    u = w/2 + cx + x' (f + b1) + y' b2, v = h/2 + cy + y' f, so f = fy, b1 = fx - fy and cx, cy
    are offsets (px) of the principal point from the image centre with COLMAP's pixel origin
    (cx_metashape = cx_colmap - w/2 = cx_opencv + 0.5 - w/2); its P1 multiplies (r^2 + 2x^2) in
    x, i.e. P1 = OpenCV's p2 and P2 = OpenCV's p1. Fisheye: the OPENCV_FISHEYE family, radial
    k1..k4 on theta, no decentering. BROWN maps one to one (f = c, b1 = B1, b2 = B2, cx = xp -
    w/2, P1, P2 unchanged), METASHAPE_FRAME is written as it is.

    Raises:
        ValueError: the model has no Metashape equivalent (one line naming the supported models).
    """
    where = "metashape_xml_text_from_params"
    m, p = _to_colmap(where, model, params, pixel_origin)
    w, h = _check_size(where, m, p, width, height)
    v = dict(zip(m.param_names, p))
    b2 = None
    if m.name == "METASHAPE_FRAME":
        proj, f, cx, cy, b1, b2 = "frame", v["f"], v["cx"], v["cy"], v["b1"], v["b2"]
        k = [v["k1"], v["k2"], v["k3"], v["k4"]]
        pp = (v["p1"], v["p2"])
    elif m.name == "BROWN":
        proj, f, cx, cy, b1, b2 = "frame", v["c"], v["xp"] - w / 2, v["yp"] - h / 2, v["B1"], v["B2"]
        k = [v["K1"], v["K2"], v["K3"]]
        pp = (v["P1"], v["P2"])
    else:
        try:
            K, dist, fisheye = opencv_from_params(m.name, p, pixel_origin="colmap")
        except ValueError:
            raise _unsupported(where, m) from None
        if fisheye:
            proj, k, pp = "fisheye", list(dist[:4]), (0.0, 0.0)
        elif m.name in ("FULL_OPENCV", "OPENCV_FULL14"):
            if np.any(dist[5:] != 0):
                raise _unsupported(where, m, " with k4.. (rational/prism/tilt) != 0")
            proj, k, pp = "frame", [dist[0], dist[1], dist[4]], (dist[3], dist[2])
        else:
            proj, k, pp = "frame", [dist[0], dist[1]], (dist[3], dist[2])
        fx, fy = K[0, 0], K[1, 1]  # K has OpenCV's pixel origin: + 0.5 to Metashape's
        f, b1, cx, cy = fy, fx - fy, K[0, 2] + 0.5 - w / 2, K[1, 2] + 0.5 - h / 2
    tags = [("projection", proj), ("width", w), ("height", h), ("f", f), ("cx", cx), ("cy", cy),
            ("b1", b1)]
    if b2 is not None and b2 != 0:
        tags.append(("b2", b2))
    tags += [(f"k{i + 1}", x) for i, x in enumerate(k)]
    tags += [("p1", pp[0]), ("p2", pp[1])]
    if date:
        tags.append(("date", date))
    body = "\n".join(f"  <{t}>{x if isinstance(x, str | int) else format(float(x), '.17g')}</{t}>"
                     for t, x in tags)
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<calibration>\n{body}\n</calibration>\n'


# ----------------------------------------------------------------------------- OpenDroneMap


def odm_cameras_json(model, width, height, params, *, make="unknown", camera_model_name="unknown",
                     pixel_origin="colmap") -> dict:
    """OpenDroneMap / OpenSfM cameras.json content: {camera id: {"projection_type": "brown",
    "width", "height", "focal_x", "focal_y", "c_x", "c_y", "k1", "k2", "p1", "p2", "k3"}}.

    OpenSfM's conventions (mapillary/OpenSfM, doc/source/geometry.rst "Normalized Image
    Coordinates", "Pixel Coordinates" and "Brown Camera"; opensfm/features.py
    normalized_image_coordinates; opensfm/src/geometry/camera_distortions_functions.h
    DistoBrown, transformations_functions.h Affine): projections are in normalized image
    coordinates, origin at the image centre, the larger image side is 1; pixel (OpenCV origin)
    = n * max(w, h) + (w - 1) / 2, i.e. n = (u_colmap - w / 2) / max(w, h). The brown camera is
    n_x = focal_x (x d_r + 2 p1 x y + p2 (r^2 + 2 x^2)) + c_x, n_y = focal_y (y d_r + 2 p2 x y +
    p1 (r^2 + 2 y^2)) + c_y, d_r = 1 + k1 r^2 + k2 r^4 + k3 r^6: OpenCV's p1, p2 order. So
    focal_x = fx / max(w, h), focal_y = fy / max(w, h), c_x = (cx_colmap - w/2) / max(w, h) =
    (cx_opencv - (w - 1)/2) / max(w, h), likewise c_y with h.

    Projection type: always "brown", which is exact for every supported model (SIMPLE_RADIAL and
    RADIAL too: focal_x = focal_y, k2 .. p2 = 0). OpenSfM's "perspective" (f, k1, k2) has no
    principal point, so it would be an approximation; "brown" is also one of ODM's --camera-lens
    choices.

    Camera id: OpenSfM's camera_id_ (opensfm/exif.py): "v2 {make} {model} {width} {height} brown
    {focal_x[:6]}", lower case, `make` removed from the model name. ODM looks cameras.json up by
    the id it derives from the images' EXIF (focal ratio from the EXIF focal length), so rename
    the key when yours differs from the one in ODM's own cameras.json.

    Raises:
        ValueError: the model has no exact Brown equivalent (one line naming the supported models).
    """
    where = "odm_cameras_json"
    try:
        fx, fy, cx, cy, k1, k2, p1, p2, k3 = brown_opencv_params(model, width, height, params,
                                                                 pixel_origin=pixel_origin)
    except ValueError as e:
        raise ValueError(str(e).replace("brown_opencv_params", where, 1)) from None
    w, h = int(width), int(height)
    s = float(max(w, h))
    cam = {"projection_type": "brown", "width": w, "height": h,
           "focal_x": fx / s, "focal_y": fy / s,
           "c_x": (cx - (w - 1) / 2) / s, "c_y": (cy - (h - 1) / 2) / s,
           "k1": k1, "k2": k2, "p1": p1, "p2": p2, "k3": k3}
    cam = {key: (val if isinstance(val, str | int) else float(val)) for key, val in cam.items()}
    mk, md = str(make), str(camera_model_name)
    if mk != "unknown":
        md = md.replace(mk, "")
    key = " ".join(["v2", mk.strip(), md.strip(), str(w), str(h), "brown",
                    str(cam["focal_x"])[:6]]).lower()
    return {key: cam}


# ----------------------------------------------------------------------------- PLY


def write_ply(path, xyz, rgb=None, comments=()) -> Path:
    """Binary little-endian PLY of points: element vertex with float64 (double) x, y, z and,
    when `rgb` (n, 3) in 0..255 is given, uchar red, green, blue; one ``comment`` header line
    per entry of `comments`. Written atomically; returns the path.

    Raises:
        ValueError: xyz not (n, 3) finite, rgb not (n, 3) in [0, 255], a comment with a newline.
    """
    from .._fileio import atomic_write_bytes

    pts = np.asarray(xyz, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"write_ply(xyz=...) must be a finite (n, 3) array, got shape {pts.shape}"
                         f"{'' if pts.ndim != 2 or pts.shape[1] != 3 else ' with NaN/inf'}.")
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if rgb is not None:
        col = np.asarray(rgb)
        if col.shape != pts.shape or not np.all(np.isfinite(col)) or col.min(initial=0) < 0 \
                or col.max(initial=0) > 255:
            raise ValueError(f"write_ply(rgb=...) must be ({len(pts)}, 3) values in 0..255, got shape "
                             f"{col.shape}.")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    lines = ["ply", "format binary_little_endian 1.0"]
    for c in comments:
        c = str(c)
        if "\n" in c or "\r" in c:
            raise ValueError(f"write_ply(comments=...): a comment must be one line, got {c!r}.")
        lines.append(f"comment {c}")
    lines.append(f"element vertex {len(pts)}")
    lines += [f"property {'double' if t == '<f8' else 'uchar'} {n}" for n, t in fields]
    lines.append("end_header")
    body = np.empty(len(pts), dtype=np.dtype(fields))
    body["x"], body["y"], body["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if rgb is not None:
        c8 = np.rint(np.asarray(rgb, dtype=np.float64)).astype(np.uint8)
        body["red"], body["green"], body["blue"] = c8[:, 0], c8[:, 1], c8[:, 2]
    path = Path(path)
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("ascii") + body.tobytes())
    return path


# ----------------------------------------------------------------------------- block exports


def write_block_exports(out_dir: str | os.PathLike, *, model, width, height, params, sigma=None,
                        covariance=None, rms_px=None, points_xyz=None, points_rgb=None,
                        make="unknown", camera_model_name="unknown") -> dict[str, Path]:
    """Write the exports of a self-calibrated block into ``out_dir/exports/``: calibration.json
    (jaxcal, `calibration_dict_from_params`, OpenCV pixel origin), opencv.yaml,
    metashape_calibration.xml, cameras.json (OpenDroneMap, `odm_cameras_json`) and points.ply
    (when `points_xyz` is given). `params` in COLMAP's pixel origin (as the bundle problem).

    A format that cannot hold the model is skipped, and calibration.json's "notes" say which and
    why (see `SUPPORTED`). Every file is written atomically. Returns {file name: path} of the
    files written.
    """
    import json

    from .._fileio import atomic_write_text
    from .calibration import calibration_dict_from_params, write_calibration

    out = Path(out_dir) / "exports"
    texts, notes = {}, []
    for name, make_text in (
        ("opencv.yaml", lambda: opencv_yaml_text_from_params(model, width, height, params, "colmap",
                                                             rms_px=rms_px)),
        ("metashape_calibration.xml",
         lambda: metashape_xml_text_from_params(model, width, height, params, "colmap")),
        ("cameras.json", lambda: json.dumps(odm_cameras_json(
            model, width, height, params, make=make, camera_model_name=camera_model_name,
            pixel_origin="colmap"), indent=2) + "\n"),
    ):
        try:
            texts[name] = make_text()
        except ValueError as e:
            notes.append(f"{name} not written: {e}")
    calib = calibration_dict_from_params(model, width, height, params, pixel_origin="colmap",
                                         sigma=sigma, covariance=covariance, rms_px=rms_px,
                                         source="jaxcal bundle adjustment (self-calibrated block)",
                                         notes=notes)
    written = {"calibration.json": write_calibration(out / "calibration.json", calib)}
    for name, text in texts.items():
        atomic_write_text(out / name, text)
        written[name] = out / name
    if points_xyz is not None:
        written["points.ply"] = write_ply(
            out / "points.ply", points_xyz, points_rgb,
            comments=("jaxcal bundle adjustment: tie points (world frame)",))
    return written
