"""Scaramuzza's omnidirectional polynomial model (OCamCalib toolbox, Scaramuzza, Martinelli,
Siegwart 2006): OCAM, parameters f, cx, cy, k2, k3, k4, c, d, e.

OCamCalib back-projects a pixel with a polynomial in its distance rho (px) from the centre:
the sensor point (x', y') = A^-1 (pixel - centre), A = [[c, d], [e, 1]] (row, column order),
and the ray is (x', y', a0 + a1 rho + a2 rho^2 + a3 rho^3 + a4 rho^4) with a1 = 0 (the
toolbox's cam2world; degree 4, its default). It projects (world2cam) by inverting that
polynomial: exactly (roots of the polynomial) or, approximately, with the fitted inverse
polynomial ``invpol`` (world2cam_fast, rho = invpol(theta)).

OCAM is that model written in jaxcal's frame and pixel order (x right, y down, z forward;
u = column, v = row: OCamCalib's frame is x along rows, y along columns, z backwards, i.e.
(y, x, -z) here) and with the polynomial scaled by its own focal length, so that the
parameters are of similar size (the raw a_k span ten orders of magnitude, which no normal
equations survive in float64):

* f = -a0 > 0, the focal length (px) at the centre; r = rho / f;
* the ray of a pixel is (x_n, y_n, w(r)), w(r) = 1 + k2 r^2 + k3 r^3 + k4 r^4, with
  (x_n, y_n) the sensor point / f, so a_k = -k_k / f^(k - 1) (k = 2, 3, 4);
* u = f (x_n + e y_n) + cx, v = f (d x_n + c y_n) + cy: OCamCalib's affine c, d, e unchanged,
  its centre (xc, yc) = (row, column) = (cy, cx), one-based in the toolbox's files.

`to_ocamcalib` / `from_ocamcalib` convert exactly (pol, xc, yc, c, d, e). Projection solves the
polynomial exactly (bounded Newton on the fisheye plane, derivatives by the implicit function
theorem), so pixel -> ray -> pixel is exact to rounding; `ocamcalib_invpol` fits the toolbox's
inverse polynomial for world2cam_fast users. Valid where the polynomial is one-to-one
(w - r w' > 0 at the solution) and the solution reproduces the ray's angle; 180-degree and wider
lenses are covered. A rotation of the camera frame about its axis can be absorbed by c, d, e
(one gauge freedom among them): calibration holds e at 0 unless told otherwise.
"""

import math

import jax.numpy as jnp
import numpy as np

from ._project import invert_2d, safe_sqrt, theta_over_r
from ._registry import CameraModel, register_model

PARAMS = ("f", "cx", "cy", "k2", "k3", "k4", "c", "d", "e")

# w(r) fitted (least squares, r in [0, 1.75] rad, i.e. to 100 degrees) to the equidistant
# lens r = theta, w = r / tan(r): angle error < 0.13 degrees, one-to-one beyond 180 degrees.
EQUIDISTANT_K = (-0.35821953, 0.05702095, -0.05562084)


def _w(k, r, r2):
    return 1.0 + r2 * (k[0] + r * k[1] + r2 * k[2])


def _dw(k, r, r2):
    return r * (2.0 * k[0] + 3.0 * r * k[1] + 4.0 * r2 * k[2])


def _fisheye_plane(xn, k):
    """Sensor point / f -> its ray's point on the fisheye plane (|.| = angle off the axis)."""
    r2 = jnp.sum(xn * xn)
    r = safe_sqrt(r2)
    return xn * theta_over_r(xn[0], xn[1], _w(k, r, r2))


def _pixel(params, xn):
    f, c, d, e = params[0], params[6], params[7], params[8]
    return f * jnp.stack([xn[0] + e * xn[1], d * xn[0] + c * xn[1]]) + params[1:3]


def _project(params, p):
    k = params[3:6]
    x, y, z = p[0], p[1], p[2]
    nonzero = (x * x + y * y + z * z) > jnp.finfo(p.dtype).tiny
    theta = jnp.arctan2(jnp.sqrt(x * x + y * y), z)
    uu = p[:2] * theta_over_r(x, y, z)
    xn = invert_2d(_fisheye_plane, uu, uu, k)  # start: the equidistant lens of focal f
    r2 = jnp.sum(xn * xn)
    r = safe_sqrt(r2)
    w = _w(k, r, r2)
    phi = jnp.arctan2(r, w)
    tol = jnp.sqrt(jnp.finfo(p.dtype).eps) * (1.0 + theta)
    valid = nonzero & (jnp.abs(phi - theta) <= tol) & (w - r * _dw(k, r, r2) > 0)
    return _pixel(params, xn), valid


def _unproject(params, uv):
    f, k, c, d, e = params[0], params[3:6], params[6], params[7], params[8]
    du, dv = (uv - params[1:3]) / f
    det = c - d * e
    det = jnp.where(jnp.abs(det) > jnp.finfo(uv.dtype).tiny, det, 1.0)  # safe where
    xn = jnp.stack([c * du - e * dv, dv - d * du]) / det
    r2 = jnp.sum(xn * xn)
    v = jnp.concatenate([xn, _w(k, safe_sqrt(r2), r2)[None]])
    return v / jnp.sqrt(jnp.sum(v * v))


def _initial(width, height, focal_px):
    """The equidistant lens of focal `focal_px` (EQUIDISTANT_K), centre, affine identity."""
    return [focal_px, width / 2.0, height / 2.0, *EQUIDISTANT_K, 1.0, 0.0, 0.0]


OCAM = register_model(
    CameraModel(
        name="OCAM", param_names=PARAMS, project=_project, unproject=_unproject, ray_kind="unit",
        beyond_hemisphere=True, focal_names=("f",), principal_point_names=("cx", "cy"),
        doc=__doc__, initial=_initial, source="OCamCalib",
    )
)


# ----------------------------------------------------------------------------- OCamCalib files


def to_ocamcalib(params, one_based: bool = True) -> dict:
    """OCamCalib's cam2world parameters from OCAM `params` (exact): {"pol": [a0, a1, a2, a3,
    a4] (a1 = 0), "xc": row, "yc": column, "c", "d", "e"}. `one_based`: the toolbox's pixel
    origin (Matlab: the top-left pixel is (1, 1)); params in OpenCV's convention, (0, 0)."""
    f, cx, cy, k2, k3, k4, c, d, e = (float(v) for v in np.asarray(params, np.float64))
    shift = 1.0 if one_based else 0.0
    return {"pol": [-f, 0.0, -k2 / f, -k3 / f**2, -k4 / f**3], "xc": cy + shift,
            "yc": cx + shift, "c": c, "d": d, "e": e}


def from_ocamcalib(pol, xc, yc, c, d, e, one_based: bool = True) -> np.ndarray:
    """OCAM params from OCamCalib's (pol = [a0, a1, ...] constant term first, as in
    calib_results.txt; xc = row, yc = column of the centre; c, d, e). Exact; ValueError when the
    polynomial is not the toolbox's degree <= 4 with a1 = 0 and a0 < 0."""
    pol = [float(a) for a in pol] + [0.0] * max(0, 5 - len(pol))
    if len(pol) > 5 and any(a != 0 for a in pol[5:]):
        raise ValueError(f"from_ocamcalib: OCAM holds a degree-4 polynomial, got degree "
                         f"{max(i for i, a in enumerate(pol) if a != 0)} ({pol}).")
    if pol[1] != 0 or not pol[0] < 0:
        raise ValueError(f"from_ocamcalib: expected a0 < 0 and a1 = 0 (OCamCalib's form), got "
                         f"a0 = {pol[0]:g}, a1 = {pol[1]:g}.")
    f = -pol[0]
    shift = 1.0 if one_based else 0.0
    return np.array([f, yc - shift, xc - shift, -pol[2] * f, -pol[3] * f**2, -pol[4] * f**3,
                     c, d, e], np.float64)


def ocamcalib_invpol(params, max_radius_px: float, degree: int = 12, num: int = 400):
    """OCamCalib's inverse polynomial (world2cam_fast: rho = sum invpol[i] t^i, t = atan(z /
    |(x, y)|) in the toolbox's frame) fitted over rho in [0, max_radius_px], the image circle.
    Returns (invpol, max error in px of rho). The exact projection is OCAM's own."""
    p = np.asarray(params, np.float64)
    f, k = p[0], p[3:6]
    rho = np.linspace(0.0, max_radius_px, num)
    r = rho / f
    w = 1.0 + k[0] * r**2 + k[1] * r**3 + k[2] * r**4
    t = np.arctan2(-w, r)  # toolbox frame: z = -w, elevation angle of the ray
    # Chebyshev-scaled least squares, then back to the monomial coefficients the files hold
    lo, hi = t.min(), t.max()
    cheb = np.polynomial.Chebyshev.fit(t, rho, degree, domain=[lo, hi])
    invpol = cheb.convert(kind=np.polynomial.Polynomial).coef
    err = float(np.max(np.abs(np.polynomial.polynomial.polyval(t, invpol) - rho)))
    return invpol, err


def image_circle_radius(params, fov_deg: float) -> float:
    """Radius (px, before the affine) of the circle where rays are fov_deg / 2 off the axis."""
    p = np.asarray(params, np.float64)
    f, k = p[0], p[3:6]
    target = math.radians(fov_deg) / 2
    lo, hi = 0.0, 10.0
    for _ in range(200):  # bisection on the angle (monotonic where the model is valid)
        mid = 0.5 * (lo + hi)
        w = 1.0 + k[0] * mid**2 + k[1] * mid**3 + k[2] * mid**4
        lo, hi = (mid, hi) if math.atan2(mid, w) < target else (lo, mid)
    return f * 0.5 * (lo + hi)
