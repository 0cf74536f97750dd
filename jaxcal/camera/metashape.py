"""Agisoft Metashape frame camera (not a COLMAP model): METASHAPE_FRAME with params
f, cx, cy, b1, b2, k1, k2, k3, k4, p1, p2, width, height (all px; k, p unitless).

Metashape (User Manual, "Camera models", frame cameras): x = X/Z, y = Y/Z, r^2 = x^2 + y^2,
  x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6 + k4 r^8) + p1 (r^2 + 2 x^2) + 2 p2 x y
  y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6 + k4 r^8) + p2 (r^2 + 2 y^2) + 2 p1 x y
  u = width / 2 + cx + x' (f + b1) + y' b2,   v = height / 2 + cy + y' f.
So cx, cy are offsets of the principal point from the image centre, b1 is affinity and b2
skew, and Metashape's p1/p2 are **swapped** relative to OpenCV's:
p1_metashape = p2_opencv, p2_metashape = p1_opencv (see jaxcal.camera.conversions).

Image size: the offsets need it, so width and height ride in the parameter vector as fixed
metadata (``metadata_names``, as COLMAP does for EQUIRECTANGULAR): set them from the image and
never refine them. Pixel origin: Metashape's image-centre convention (w/2, h/2) puts the
top-left pixel centre at (0.5, 0.5), as COLMAP does (OpenCV: (0, 0)). Metashape's p3, p4
(higher-order decentering) are not modelled (taken as 0). Perspective: valid where z > 0,
cam_from_img returns (x/z, y/z).
"""

import jax.numpy as jnp

from ._project import invert_2d
from ._registry import CameraModel, register_model

PARAM_NAMES = ("f", "cx", "cy", "b1", "b2", "k1", "k2", "k3", "k4", "p1", "p2", "width", "height")


def _distort(extra, xy):
    """Metashape radial k1..k4 and (swapped) decentering p1, p2 on the z = 1 plane."""
    k1, k2, k3, k4, p1, p2 = extra
    x, y = xy
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)))
    return jnp.stack([x * radial + p1 * (r2 + 2 * x * x) + 2 * p2 * x * y,
                      y * radial + p2 * (r2 + 2 * y * y) + 2 * p1 * x * y])


def _project(params, p):
    f, cx, cy, b1, b2 = params[:5]
    width, height = params[11], params[12]
    z = p[2]
    valid = z > jnp.finfo(p.dtype).eps
    z_safe = jnp.where(valid, z, 1.0)  # safe where
    xd, yd = _distort(params[5:11], p[:2] / z_safe)
    return jnp.stack([width / 2 + cx + xd * (f + b1) + yd * b2, height / 2 + cy + yd * f]), valid


def _unproject(params, uv):
    f, cx, cy, b1, b2 = params[:5]
    width, height = params[11], params[12]
    yd = (uv[1] - height / 2 - cy) / f
    xd = (uv[0] - width / 2 - cx - yd * b2) / (f + b1)
    xy_d = jnp.stack([xd, yd])
    return invert_2d(lambda xy, extra: _distort(extra, xy), xy_d, xy_d, params[5:11])


METASHAPE_FRAME = register_model(
    CameraModel(
        name="METASHAPE_FRAME", param_names=PARAM_NAMES, project=_project, unproject=_unproject,
        focal_names=("f",), principal_point_names=("cx", "cy"),
        metadata_names=("width", "height"), doc=__doc__, source="Metashape",
        initial=lambda w, h, f: [f, 0.0, 0.0] + [0.0] * 8 + [float(w), float(h)],
    )
)
