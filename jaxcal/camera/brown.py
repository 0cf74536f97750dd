"""Brown-Conrady photogrammetric frame model, forward form (not a COLMAP model): BROWN with
params c, xp, yp, K1, K2, K3, P1, P2, B1, B2.

x = X/Z, y = Y/Z (jaxcal's frame: x right, y down, z forward), r^2 = x^2 + y^2,
  x_d = x (1 + K1 r^2 + K2 r^4 + K3 r^6) + P1 (r^2 + 2 x^2) + 2 P2 x y
  y_d = y (1 + K1 r^2 + K2 r^4 + K3 r^6) + P2 (r^2 + 2 y^2) + 2 P1 x y
  u = xp + (c + B1) x_d + B2 y_d,   v = yp + c y_d.
Units: c, xp, yp, B1, B2 in px; xp, yp are the absolute principal point (no offset from the
image centre; sign: + is right / down), pixel origin as estimated. K, P are dimensionless (on the
z = 1 plane): Australis/Fraser values in mm relate by K1 = K1_mm c_mm^2, K2 = K2_mm c_mm^4,
K3 = K3_mm c_mm^6, P = P_mm c_mm. P1 multiplies (r^2 + 2 x^2) in x as in Fraser (1997) and
Metashape, i.e. P1 = OpenCV's p2, P2 = OpenCV's p1. This is the projection (forward) form;
Fraser's self-calibration corrects *measured* coordinates instead, which agrees to first order in
the distortion. Perspective: valid where z > 0; cam_from_img returns (x/z, y/z).
"""

import jax.numpy as jnp

from ._project import invert_2d
from ._registry import CameraModel, register_model


def _distort(extra, xy):
    """Radial K1..K3 and decentering P1, P2 (Fraser's convention) on the z = 1 plane."""
    k1, k2, k3, p1, p2 = extra
    x, y = xy
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return jnp.stack([x * radial + p1 * (r2 + 2 * x * x) + 2 * p2 * x * y,
                      y * radial + p2 * (r2 + 2 * y * y) + 2 * p1 * x * y])


def _project(params, p):
    c, xp, yp, b1, b2 = params[0], params[1], params[2], params[8], params[9]
    z = p[2]
    valid = z > jnp.finfo(p.dtype).eps
    z_safe = jnp.where(valid, z, 1.0)  # safe where
    xd, yd = _distort(params[3:8], p[:2] / z_safe)
    return jnp.stack([xp + (c + b1) * xd + b2 * yd, yp + c * yd]), valid


def _unproject(params, uv):
    c, xp, yp, b1, b2 = params[0], params[1], params[2], params[8], params[9]
    yd = (uv[1] - yp) / c
    xd = (uv[0] - xp - b2 * yd) / (c + b1)
    xy_d = jnp.stack([xd, yd])
    return invert_2d(lambda xy, extra: _distort(extra, xy), xy_d, xy_d, params[3:8])


BROWN = register_model(
    CameraModel(
        name="BROWN", param_names=("c", "xp", "yp", "K1", "K2", "K3", "P1", "P2", "B1", "B2"),
        project=_project, unproject=_unproject, focal_names=("c",),
        principal_point_names=("xp", "yp"), doc=__doc__, source="Brown/Fraser",
    )
)
