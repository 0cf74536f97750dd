"""img_from_cam / cam_from_img / Jacobians, written once for every registered model.

Conventions (all models):
* camera frame: x right, y down, z forward (optical axis); points in front have z > 0
  (BAL is the exception, documented in bal.py).
* pixels: u = fx * x_distorted + cx, v = fy * y_distorted + cy, no pixel-origin shift.
  Parameters estimated by COLMAP put the centre of the top-left pixel at (0.5, 0.5),
  OpenCV's at (0, 0); convert with `jaxcal.camera.shift_pixel_origin`.
* distortion direction: "forward" -- models map undistorted normalized coordinates to
  distorted ones (as COLMAP and OpenCV do); cam_from_img inverts that iteratively.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._registry import CameraModel, get_model


def _as_array(x):
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _broadcast_call(fn, params, pts, in_dim: int):
    """Apply single-point `fn(params, pt)` over broadcast leading dimensions."""
    batch = jnp.broadcast_shapes(params.shape[:-1], pts.shape[:-1])
    params_b = jnp.broadcast_to(params, batch + params.shape[-1:]).reshape(-1, params.shape[-1])
    pts_b = jnp.broadcast_to(pts, batch + pts.shape[-1:]).reshape(-1, in_dim)
    out = jax.vmap(fn)(params_b, pts_b)
    return jax.tree_util.tree_map(lambda o: o.reshape(batch + o.shape[1:]), out)


def img_from_cam(model_name, params, points_cam):
    """Project camera-frame points to pixels.

    model_name: registry name or CameraModel. params: (*batch, num_params) in the model's
    order. points_cam: (*batch, 3). Leading dimensions broadcast.
    Returns (pixels (*batch, 2), valid (*batch,) bool). Invalid points (behind the camera,
    outside the model's domain) get finite placeholder pixels, never NaN.
    """
    model = get_model(model_name)
    params, points_cam = _as_array(params), _as_array(points_cam)
    model.check_params(params)
    if points_cam.shape[-1:] != (3,):
        raise ValueError(f"img_from_cam: points_cam must have shape (..., 3), got {points_cam.shape}.")
    return _broadcast_call(model.project, params, points_cam, 3)


def cam_from_img(model_name, params, pixels):
    """Unproject pixels to normalized camera coordinates.

    Returns (*batch, 2) points on the z = 1 plane for perspective models, or (*batch, 3) unit
    rays for models with ``ray_kind == "unit"`` (fisheye models reaching 90 degrees and beyond,
    EQUIRECTANGULAR). Differentiable (implicit function theorem through the Newton inverse).
    """
    model = get_model(model_name)
    params, pixels = _as_array(params), _as_array(pixels)
    model.check_params(params)
    if pixels.shape[-1:] != (2,):
        raise ValueError(f"cam_from_img: pixels must have shape (..., 2), got {pixels.shape}.")
    return _broadcast_call(model.unproject, params, pixels, 2)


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


# ----------------------------------------------------------------------------- building blocks


def invert_2d(fn: Callable, target, x0, *args):
    """Solve fn(x, *args) == target for x (2-vector) by Newton; differentiable by IFT.

    Iteration count is bounded; the result is finite even when Newton stalls.
    """
    def residual(x, a):
        return fn(x, *a) - target

    dtype = jnp.asarray(target).dtype
    tol = 100 * jnp.finfo(dtype).eps
    sol = optx.root_find(
        residual, optx.Newton(rtol=tol, atol=tol), x0, args=args, max_steps=64, throw=False
    )
    return jnp.where(jnp.all(jnp.isfinite(sol.value)), sol.value, x0)


def perspective_model(
    name: str,
    param_names: tuple[str, ...],
    distort: Callable,
    *,
    focal_names=("fx", "fy"),
    principal_point_names=("cx", "cy"),
    doc: str = "",
) -> CameraModel:
    """A central perspective model: divide by z, distort on the z=1 plane, scale and shift.

    `distort(extra, xy) -> xy_distorted` works on one point; `extra` holds the parameters after
    focal lengths and principal point, in order. Valid where z > 0.
    """
    n_f = len(focal_names)
    n_fc = n_f + 2

    def _focal(params):
        return params[:n_f] if n_f == 2 else jnp.stack([params[0], params[0]])

    def project(params, p):
        z = p[2]
        valid = z > jnp.finfo(p.dtype).tiny
        z_safe = jnp.where(valid, z, 1.0)  # safe where: untaken branch stays finite
        xy = p[:2] / z_safe
        xy_d = distort(params[n_fc:], xy)
        uv = _focal(params) * xy_d + params[n_f:n_fc]
        return uv, valid

    def unproject(params, uv):
        xy_d = (uv - params[n_f:n_fc]) / _focal(params)
        return invert_2d(lambda xy, extra: distort(extra, xy), xy_d, xy_d, params[n_fc:])

    return CameraModel(
        name=name,
        param_names=param_names,
        project=project,
        unproject=unproject,
        focal_names=tuple(focal_names),
        principal_point_names=tuple(principal_point_names),
        doc=doc or (distort.__doc__ or ""),
    )
