"""OpenCV intrinsics (camera matrix K, distCoeffs) <-> jaxcal/COLMAP parameter vectors, and
cv2.FileStorage YAML read/write.

distCoeffs order is OpenCV's: (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x,
tau_y]]]]), 4, 5, 8, 12 or 14 entries; fisheye D is (k1, k2, k3, k4). COLMAP's FULL_OPENCV
order (k1, k2, p1, p2, k3, k4, k5, k6) happens to be OpenCV's for the first 8 coefficients;
OPENCV_FULL14 continues with OpenCV's remaining six. The mapping is only a re-ordering plus the
pixel-origin shift:

* ``pixel_origin`` (required, explicit): the convention of the jaxcal parameters on the jaxcal
  side. ``"opencv"`` keeps cx, cy as they are (top-left pixel centre at (0, 0)); ``"colmap"``
  adds 0.5 px going from OpenCV to jaxcal and subtracts it going back (centre at (0.5, 0.5)).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..camera import get_model

_SHIFT = {"opencv": 0.0, "colmap": 0.5}


def _shift(pixel_origin: str) -> float:
    try:
        return _SHIFT[pixel_origin]
    except KeyError:
        raise ValueError(f"pixel_origin={pixel_origin!r}: use 'opencv' or 'colmap'.") from None


def params_from_opencv(camera_matrix, dist_coeffs, *, pixel_origin: str, fisheye: bool = False):
    """(model_name, params) for OpenCV's K (3, 3) and distCoeffs.

    The smallest exact model is chosen: OPENCV_FISHEYE for ``fisheye=True`` (4 coefficients);
    OPENCV for 4 or 5 coefficients with k3 = 0; FULL_OPENCV for up to 8; OPENCV_FULL14 for 12/14
    (or FULL_OPENCV when the extra ones are all 0).

    Raises:
        ValueError: K not of the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (skew has no COLMAP
            equivalent), a coefficient count OpenCV does not accept, or non-finite values.
    """
    K = np.asarray(camera_matrix, dtype=np.float64)
    d = np.asarray(dist_coeffs, dtype=np.float64).ravel()
    if K.shape != (3, 3) or K[0, 1] != 0 or K[1, 0] != 0 or np.any(K[2] != [0, 0, 1]):
        raise ValueError(f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), "
                         f"got {K.tolist()}.")
    if not (np.isfinite(K).all() and np.isfinite(d).all()):
        raise ValueError("camera_matrix / dist_coeffs contain NaN or inf.")
    s = _shift(pixel_origin)
    fc = np.array([K[0, 0], K[1, 1], K[0, 2] + s, K[1, 2] + s])
    if fisheye:
        if d.size != 4:
            raise ValueError(f"fisheye dist_coeffs must have 4 entries (k1..k4), got {d.size}.")
        return "OPENCV_FISHEYE", np.r_[fc, d]
    if d.size not in (0, 4, 5, 8, 12, 14):
        raise ValueError(f"dist_coeffs must have 4, 5, 8, 12 or 14 entries (OpenCV), got {d.size}.")
    d14 = np.zeros(14)
    d14[: d.size] = d
    if np.all(d14[4:] == 0):
        return "OPENCV", np.r_[fc, d14[:4]]
    if np.all(d14[8:] == 0):
        return "FULL_OPENCV", np.r_[fc, d14[:8]]
    return "OPENCV_FULL14", np.r_[fc, d14]


def opencv_from_params(model_name, params, *, pixel_origin: str):
    """(K (3, 3), distCoeffs, fisheye: bool) for a jaxcal model with an OpenCV equivalent.

    Pinhole models give at least 5 coefficients (k3 = 0 appended), FULL_OPENCV 8,
    OPENCV_FULL14 14; SIMPLE_* / RADIAL models embed with zeros; fisheye models give D (4).

    Raises:
        ValueError: the model has no OpenCV equivalent (use jaxcal.camera.conversions.convert).
    """
    from ..camera.conversions import _by_name, _embeds

    model = get_model(model_name)
    p = np.asarray(params, dtype=np.float64)
    model.check_params(p)
    s = _shift(pixel_origin)
    if _embeds(model.name, "OPENCV_FISHEYE"):
        q, fisheye = _by_name(model.name, p, "OPENCV_FISHEYE"), True
        dist = q[4:]
    elif _embeds(model.name, "OPENCV_FULL14"):
        q, fisheye = _by_name(model.name, p, "OPENCV_FULL14"), False
        n = 14 if model.name == "OPENCV_FULL14" else 8 if model.name == "FULL_OPENCV" else 5
        dist = q[4:4 + n]
    else:
        raise ValueError(f"Camera model {model.name!r} has no OpenCV equivalent; convert it with "
                         f"jaxcal.camera.conversions.convert(..., 'OPENCV_FULL14', ...) first.")
    K = np.array([[q[0], 0, q[2] - s], [0, q[1], q[3] - s], [0, 0, 1.0]])
    return K, dist, fisheye


def opencv_distortion(model, params) -> tuple[str, np.ndarray] | None:
    """("pinhole" | "fisheye", distCoeffs) in OpenCV's order, or None when the model has no
    OpenCV equivalent. "pinhole" coefficients have at least 5 entries (k3 = 0 added).
    The mapping itself is `opencv_from_params`."""
    try:
        _, dist, fisheye = opencv_from_params(model, params, pixel_origin="opencv")
    except ValueError:
        return None
    return ("fisheye" if fisheye else "pinhole"), np.asarray(dist, np.float64)


def read_opencv_yaml(path: str | os.PathLike) -> dict:
    """Read a cv2.FileStorage YAML/XML/JSON calibration: {"camera_matrix": (3, 3),
    "dist_coeffs": (n,), "width": int | None, "height": int | None}. Keys accepted:
    camera_matrix | K, distortion_coefficients | dist_coeffs | D, image_width, image_height.

    Raises:
        jaxcal.io.FormatError: missing file or keys, naming the path and the key.
    """
    import cv2

    from ._errors import FormatError

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "no such file")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        def first(*keys):
            for k in keys:
                node = fs.getNode(k)
                if not node.empty():
                    return node
            return None

        K = first("camera_matrix", "K", "cameraMatrix")
        D = first("distortion_coefficients", "dist_coeffs", "D", "distCoeffs")
        if K is None or D is None:
            missing = "camera_matrix" if K is None else "distortion_coefficients"
            raise FormatError(path, None, f"missing key {missing!r}")
        w, h = first("image_width"), first("image_height")
        return {
            "camera_matrix": np.asarray(K.mat(), dtype=np.float64),
            "dist_coeffs": np.asarray(D.mat(), dtype=np.float64).ravel(),
            "width": int(w.real()) if w is not None else None,
            "height": int(h.real()) if h is not None else None,
        }
    finally:
        fs.release()


def write_opencv_yaml(path: str | os.PathLike, camera_matrix, dist_coeffs, width: int,
                      height: int, *, overwrite: bool = False) -> None:
    """Write camera_matrix, distortion_coefficients, image_width, image_height as cv2.FileStorage
    YAML, atomically; refuses an existing file unless ``overwrite``."""
    import cv2

    from .._fileio import atomic_write_text

    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it.")
    fs = cv2.FileStorage(".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", int(width))
    fs.write("image_height", int(height))
    fs.write("camera_matrix", np.asarray(camera_matrix, dtype=np.float64))
    fs.write("distortion_coefficients", np.asarray(dist_coeffs, dtype=np.float64).reshape(1, -1))
    atomic_write_text(path, fs.releaseAndGetString())
