"""img_from_cam / cam_from_img / Jacobians, written once for every registered model.

Conventions (all models):
* camera frame: x right, y down, z forward (optical axis); points in front have z > 0
  (BAL is the exception, documented in bal.py).
* pixels: u = fx * x_distorted + cx, v = fy * y_distorted + cy, no pixel-origin shift.
  Parameters estimated by COLMAP put the centre of the top-left pixel at (0.5, 0.5),
  OpenCV's at (0, 0); convert with `jaxcal.camera.shift_pixel_origin`.
* distortion direction: "forward" -- models map undistorted normalized coordinates to
  distorted ones (as COLMAP and OpenCV do); cam_from_img inverts that iteratively.
* perspective models, EUCM and division (``ray_kind == "plane"``) unproject to (x/z, y/z),
  exactly what pycolmap's ``Camera.cam_from_img`` returns. Fisheye and equirectangular models
  (``ray_kind == "unit"``) unproject to a unit ray (x, y, z), which stays defined at and beyond
  90 degrees off-axis; pycolmap's ``cam_from_img`` for those is ray[:2] / ray[2] (only for
  ray[2] > 0), its ``cam_ray_from_img`` is the ray itself.
* every model's ``cam_ray_from_img`` returns unit rays plus a validity flag (the pixel
  reprojects onto itself), whatever its ``ray_kind``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._typing import Array, Bool, Float
from ._registry import CameraModel, get_model

Params = Float[Array, "*batch num_params"]


def _as_array(x):
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_finite(x, what: str, names: tuple[str, ...] | None = None) -> None:
    """ValueError naming the first non-finite entry of a concrete array (no-op under jit)."""
    if not _is_concrete(x):
        return
    a = np.asarray(x)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        label = f" ({names[idx[-1]]})" if names is not None and idx[-1] < len(names) else ""
        raise ValueError(
            f"{what} contains NaN/inf at index {idx}{label}: got {a[idx]!r}; "
            f"pass finite values."
        )


def _checked_inputs(fn: str, model_name, params, x, x_name: str, x_dim: int, finite_x=False):
    """Shared entry-point checks: the model, params (count and finiteness, named) and the last
    axis of `x`. Returns (model, params, x) as arrays."""
    model = get_model(model_name)
    params, x = _as_array(params), _as_array(x)
    model.check_params(params)
    if x.shape[-1:] != (x_dim,):
        raise ValueError(f"{fn}: {x_name} must have shape (..., {x_dim}), got {x.shape}.")
    _check_finite(params, f"{fn}({model.name!r}) params", model.param_names)
    if finite_x:
        _check_finite(x, f"{fn}({model.name!r}) {x_name}")
    return model, params, x


def _broadcast_call(fn, params, pts, in_dim: int):
    """Apply single-point `fn(params, pt)` over broadcast leading dimensions."""
    batch = jnp.broadcast_shapes(params.shape[:-1], pts.shape[:-1])
    params_b = jnp.broadcast_to(params, batch + params.shape[-1:]).reshape(-1, params.shape[-1])
    pts_b = jnp.broadcast_to(pts, batch + pts.shape[-1:]).reshape(-1, in_dim)
    if params.ndim == 1:  # shared parameters: do not materialise one copy per point
        out = jax.vmap(fn, in_axes=(None, 0))(params, pts_b)
    else:
        out = jax.vmap(fn)(params_b, pts_b)
    return jax.tree_util.tree_map(lambda o: o.reshape(batch + o.shape[1:]), out)


def img_from_cam(
    model_name: "str | CameraModel", params: Params, points_cam: Float[Array, "*batch 3"]
) -> tuple[Float[Array, "*batch 2"], Bool[Array, " *batch"]]:
    """Project camera-frame points to pixels.

    Args:
        model_name: registry name (e.g. ``"OPENCV"``) or a CameraModel.
        params: (*batch, num_params), in the model's order (``get_model(name).param_names``).
        points_cam: (*batch, 3) points in the camera frame. Leading dimensions broadcast.

    Returns:
        (pixels (*batch, 2), valid (*batch,) bool). Invalid points (behind the camera, outside
        the model's domain, non-finite coordinates) get finite placeholder pixels, never NaN.

    Raises:
        ValueError: unknown model, wrong parameter count, bad shapes, non-finite params.

    Example:
        >>> uv, ok = img_from_cam("PINHOLE", [100.0, 100.0, 50.0, 40.0], [0.1, 0.2, 1.0])
        >>> [round(float(t), 6) for t in uv], bool(ok)
        ([60.0, 60.0], True)
    """
    model, params, points_cam = _checked_inputs("img_from_cam", model_name, params, points_cam,
                                                "points_cam", 3)
    return _img_from_cam_impl(model, params, points_cam)


@functools.partial(jax.jit, static_argnums=0)
def _img_from_cam_impl(model, params, points_cam):
    def one(p, x):
        finite = jnp.all(jnp.isfinite(x))
        x = jnp.where(finite, x, jnp.array([0.0, 0.0, 1.0], x.dtype))  # keep the output finite
        uv, valid = model.project(p, x)
        return uv, valid & finite

    return _broadcast_call(one, params, points_cam, 3)


def cam_from_img(
    model_name: "str | CameraModel", params: Params, pixels: Float[Array, "*batch 2"]
) -> Float[Array, "*batch _"]:
    """Unproject pixels to normalized camera coordinates.

    Returns (*batch, 2) points (x/z, y/z) on the z = 1 plane for perspective models, or
    (*batch, 3) unit rays for models with ``ray_kind == "unit"`` (fisheye models reaching 90
    degrees and beyond, EQUIRECTANGULAR). Differentiable (implicit function
    theorem through the Newton inverse). Use `cam_ray_from_img` for a validity flag.

    Raises:
        ValueError: unknown model, wrong parameter count, bad shapes, non-finite inputs.
    """
    model, params, pixels = _checked_inputs("cam_from_img", model_name, params, pixels, "pixels", 2,
                                            finite_x=True)
    return _cam_from_img_impl(model, params, pixels)


@functools.partial(jax.jit, static_argnums=0)
def _cam_from_img_impl(model, params, pixels):
    return _broadcast_call(model.unproject, params, pixels, 2)


def _default_cam_ray(model: CameraModel):
    if model.cam_ray is not None:
        return model.cam_ray
    if model.ray_kind == "unit":
        return model.unproject

    def ray(params, uv):
        xy = model.unproject(params, uv)
        v = jnp.concatenate([xy, jnp.ones_like(xy[:1])])
        return v / jnp.sqrt(jnp.sum(v * v))

    return ray


def cam_ray_from_img(
    model_name: "str | CameraModel", params: Params, pixels: Float[Array, "*batch 2"]
) -> tuple[Float[Array, "*batch 3"], Bool[Array, " *batch"]]:
    """Unit rays (*batch, 3) for pixels (*batch, 2), plus valid (*batch,).

    ``valid`` is true where the ray lies in the model's domain and reprojects onto the pixel
    within sqrt(eps) * (1 + |pixel|) px (so pixels outside the image circle of a fisheye, or
    past the fold of a strongly distorted polynomial, are flagged); invalid rays are finite.
    """
    model, params, pixels = _checked_inputs("cam_ray_from_img", model_name, params, pixels, "pixels", 2)
    return _cam_ray_from_img_impl(model, params, pixels)


@functools.partial(jax.jit, static_argnums=0)
def _cam_ray_from_img_impl(model, params, pixels):
    ray_fn = _default_cam_ray(model)

    def one(p, uv):
        finite = jnp.all(jnp.isfinite(uv))
        uv = jnp.where(finite, uv, jnp.zeros_like(uv))
        ray = ray_fn(p, uv)
        ok = jnp.all(jnp.isfinite(ray))
        ray = jnp.where(ok, ray, jnp.array([0.0, 0.0, 1.0], ray.dtype))
        uv2, pvalid = model.project(p, ray)
        tol = jnp.sqrt(jnp.finfo(uv.dtype).eps) * (1.0 + jnp.max(jnp.abs(uv)))
        close = jnp.all(jnp.abs(uv2 - uv) <= tol)
        return ray, finite & ok & pvalid & close

    return _broadcast_call(one, params, pixels, 2)


def img_from_cam_jacobians(model_name, params, point_cam):
    """d pixel / d params (2, num_params) and d pixel / d point_cam (2, 3) at one point."""
    model = get_model(model_name)
    f = lambda p, x: model.project(p, x)[0]  # noqa: E731
    return jax.jacfwd(f, argnums=(0, 1))(_as_array(params), _as_array(point_cam))


def shift_pixel_origin(model_name, params, shift):
    """Parameters with the principal point moved by `shift` px (e.g. +0.5 takes OpenCV's
    origin -- top-left pixel centre at (0, 0) -- to COLMAP's, where it is at (0.5, 0.5))."""
    model = get_model(model_name)
    p = np.array(params, dtype=np.float64, copy=True)
    for n in model.principal_point_names:
        p[..., model.index(n)] += shift
    return p


# ----------------------------------------------------------------------------- safe math


def _eps(x):
    return jnp.finfo(jnp.asarray(x).dtype).eps


def safe_sqrt(x2):
    """sqrt with a finite gradient at 0 (returns 0 there, gradient 0)."""
    pos = x2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x2, 1.0)), 0.0)


def atan_over_sq(t2):
    """atan(t) / t as a function of t^2 >= 0; series near 0 keeps value and gradients exact."""
    small = t2 < jnp.sqrt(_eps(t2))
    t = jnp.sqrt(jnp.where(small, 1.0, t2))  # safe where: untaken branch stays finite
    return jnp.where(small, 1.0 - t2 / 3.0 + t2 * t2 / 5.0, jnp.arctan(t) / t)


def tan_over_sq(t2):
    """tan(t) / t as a function of t^2 >= 0 (t < pi/2)."""
    small = t2 < jnp.sqrt(_eps(t2))
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    return jnp.where(small, 1.0 + t2 / 3.0 + 2.0 * t2 * t2 / 15.0, jnp.tan(t) / t)


def sinc_sq(t2):
    """sin(t) / t as a function of t^2 >= 0."""
    small = t2 < jnp.sqrt(_eps(t2))
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    return jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(t) / t)


def theta_over_r(x, y, z):
    """theta / r with theta = atan2(r, z), r = hypot(x, y): the fisheye radial scale.

    Equal to atan(r/z)/(r/z) / z in front of the camera (COLMAP's FisheyeFromNormal), but
    defined for every direction (z <= 0 included, theta up to pi). Exact series near the axis,
    so values and gradients are finite at r = 0; returns 0 where r = 0 and z <= 0.
    """
    r2 = x * x + y * y
    z_pos = z > 0
    z_safe = jnp.where(z_pos, z, 1.0)
    t2 = r2 / (z_safe * z_safe)
    small = z_pos & (t2 < jnp.sqrt(_eps(r2)))
    degenerate = (~small) & (r2 <= jnp.finfo(r2.dtype).tiny)
    r = jnp.sqrt(jnp.where(small | degenerate, 1.0, r2))  # safe where
    series = (1.0 - t2 / 3.0 + t2 * t2 / 5.0) / z_safe
    return jnp.where(small, series, jnp.where(degenerate, 0.0, jnp.arctan2(r, z) / r))


# ----------------------------------------------------------------------------- building blocks


def _solve_2x2(J, r):
    """J^-1 r for a 2x2 J by Cramer's rule; r itself where J is singular (stays finite)."""
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    ok = jnp.abs(det) > jnp.finfo(J.dtype).tiny
    det_safe = jnp.where(ok, det, 1.0)
    x = jnp.stack([J[1, 1] * r[0] - J[0, 1] * r[1], J[0, 0] * r[1] - J[1, 0] * r[0]]) / det_safe
    return jnp.where(ok, x, r)


def _bounded_newton(f, x0, max_steps: int):
    """Newton on f(x) = 0 with COLMAP's trust region (|step| <= max(0.1 |x|, 0.1)), stopping
    once the step is below 4 eps (1 + |x|) or after `max_steps`. Finite by construction."""
    eps = jnp.finfo(x0.dtype).eps

    def step(x):
        r, J = f(x), jax.jacfwd(f)(x)
        d = _solve_2x2(J, r)
        radius2 = jnp.maximum(0.01 * jnp.sum(x * x), 0.01)
        n2 = jnp.sum(d * d)
        d = d * jnp.where(n2 > radius2, jnp.sqrt(radius2 / jnp.where(n2 > 0, n2, 1.0)), 1.0)
        x_new = x - d
        ok = jnp.all(jnp.isfinite(x_new))
        return jnp.where(ok, x_new, x), jnp.where(ok, n2, 0.0)

    def cond(state):
        i, x, n2 = state
        return (i < max_steps) & (n2 > (4 * eps) ** 2 * (1 + jnp.sum(x * x)))

    def body(state):
        i, x, _ = state
        x_new, n2 = step(x)
        return i + 1, x_new, n2

    _, x, _ = jax.lax.while_loop(cond, body, (0, x0, jnp.asarray(jnp.inf, x0.dtype)))
    return x


def invert_2d(fn: Callable, target, x0, *args, max_steps: int = 50):
    """Solve fn(x, *args) == target for x (2-vector) by bounded Newton; differentiable by IFT.

    The solve is a trust-region Newton (as COLMAP's IterativeUndistortion) inside
    `jax.lax.custom_root`, so derivatives with respect to `target` and `args` come from the
    implicit function theorem (dx = -J^-1 dfn), not from unrolling the loop. The iteration count
    is bounded and the result is finite even when Newton stalls. jit- and vmap-able.
    """
    def residual(x):
        return fn(x, *args) - target

    def solve(f, x_init):
        return _bounded_newton(f, x_init, max_steps)

    def tangent_solve(g, y):
        return _solve_2x2(jax.jacfwd(g)(y), y)

    return jax.lax.custom_root(residual, x0, solve, tangent_solve)


def _focal_pair(params, n_f: int):
    return params[:n_f] if n_f == 2 else jnp.stack([params[0], params[0]])


def perspective_model(
    name: str,
    param_names: tuple[str, ...],
    distort: Callable,
    *,
    focal_names=("fx", "fy"),
    principal_point_names=("cx", "cy"),
    doc: str = "",
    undistort: Callable | None = None,
    source: str = "COLMAP",
    initial: Callable | None = None,
) -> CameraModel:
    """A central perspective model: divide by z, distort on the z=1 plane, scale and shift.

    `distort(extra, xy) -> xy_distorted` works on one point; `extra` holds the parameters after
    focal lengths and principal point, in order. Valid where z > 0. `undistort(extra,
    xy_distorted) -> xy`, when given, is a closed-form inverse used instead of Newton.
    """
    n_f = len(focal_names)
    n_fc = n_f + 2

    def project(params, p):
        z = p[2]
        valid = z > jnp.finfo(p.dtype).eps  # COLMAP: w < epsilon fails
        z_safe = jnp.where(valid, z, 1.0)  # safe where: untaken branch stays finite
        xy = p[:2] / z_safe
        xy_d = distort(params[n_fc:], xy)
        uv = _focal_pair(params, n_f) * xy_d + params[n_f:n_fc]
        return uv, valid

    def unproject(params, uv):
        xy_d = (uv - params[n_f:n_fc]) / _focal_pair(params, n_f)
        if undistort is not None:
            return undistort(params[n_fc:], xy_d)
        return invert_2d(lambda xy, extra: distort(extra, xy), xy_d, xy_d, params[n_fc:])

    return CameraModel(
        name=name,
        param_names=param_names,
        project=project,
        unproject=unproject,
        focal_names=tuple(focal_names),
        principal_point_names=tuple(principal_point_names),
        doc=doc or (distort.__doc__ or ""),
        source=source,
        initial=initial,
    )


def fisheye_model(
    name: str,
    param_names: tuple[str, ...],
    distort: Callable | None,
    *,
    focal_names=("fx", "fy"),
    principal_point_names=("cx", "cy"),
    doc: str = "",
    source: str = "COLMAP",
    max_theta: float = math.pi * (1.0 - 1e-6),
) -> CameraModel:
    """A fisheye model: angle theta = atan2(r, z) off the axis, the "fisheye plane" point
    (x, y) * theta / r (|.| = theta, rad), distortion on that plane, then focal and centre.

    Valid for every direction with theta < `max_theta` (default: just under pi), so points at
    and beyond 90 degrees project (COLMAP's own ImgFromCam stops at z > 0; where both are
    defined they agree). ``cam_from_img`` returns unit rays (ray_kind "unit").
    """
    n_f = len(focal_names)
    n_fc = n_f + 2

    def project(params, p):
        x, y, z = p[0], p[1], p[2]
        nonzero = (x * x + y * y + z * z) > jnp.finfo(p.dtype).tiny
        theta = jnp.arctan2(jnp.sqrt(x * x + y * y), z)  # only feeds the boolean below
        valid = nonzero & (theta < max_theta)
        uu = p[:2] * theta_over_r(x, y, z)
        xy_d = uu if distort is None else distort(params[n_fc:], uu)
        uv = _focal_pair(params, n_f) * xy_d + params[n_f:n_fc]
        return uv, valid

    def unproject(params, uv):
        xy_d = (uv - params[n_f:n_fc]) / _focal_pair(params, n_f)
        if distort is None:
            uu = xy_d
        else:
            uu = invert_2d(lambda xy, extra: distort(extra, xy), xy_d, xy_d, params[n_fc:])
        th2 = jnp.sum(uu * uu)
        th = safe_sqrt(th2)
        return jnp.concatenate([uu * sinc_sq(th2), jnp.cos(th)[None]])

    return CameraModel(
        name=name,
        param_names=param_names,
        project=project,
        unproject=unproject,
        ray_kind="unit",
        beyond_hemisphere=True,
        focal_names=tuple(focal_names),
        principal_point_names=tuple(principal_point_names),
        doc=doc or ((distort.__doc__ or "") if distort is not None else ""),
        source=source,
    )
