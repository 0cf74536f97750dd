"""The BAL / Snavely (Bundler) camera model of the "Bundle Adjustment in the Large" files.

Parameters (f, k1, k2). The camera looks down **-z**: a point P in the camera frame is in
front when P_z < 0; p = -P[:2] / P_z, r^2 = |p|^2, pixel = f (1 + k1 r^2 + k2 r^4) p, with
the origin at the image centre (no principal point) and y up as in Bundler.
"""

import jax.numpy as jnp

from ._project import invert_2d
from ._registry import CameraModel, register_model


def _distort(extra, xy):
    r2 = jnp.sum(xy * xy)
    return xy * (1 + extra[0] * r2 + extra[1] * r2 * r2)


def _project(params, p):
    z = p[2]
    valid = z < -jnp.finfo(p.dtype).tiny
    z_safe = jnp.where(valid, z, -1.0)  # safe where: untaken branch stays finite
    xy = -p[:2] / z_safe
    return params[0] * _distort(params[1:], xy), valid


def _unproject(params, uv):
    """Returns p = -P[:2]/P_z (the point on the z = -1 plane is (p, -1))."""
    xy_d = uv / params[0]
    return invert_2d(lambda xy, extra: _distort(extra, xy), xy_d, xy_d, params[1:])


def _cam_ray(params, uv):
    """Unit ray (p, -1) / |(p, -1)|: BAL cameras look down -z."""
    p = _unproject(params, uv)
    v = jnp.concatenate([p, -jnp.ones_like(p[:1])])
    return v / jnp.sqrt(jnp.sum(v * v))


BAL = register_model(
    CameraModel(
        name="BAL",
        param_names=("f", "k1", "k2"),
        project=_project,
        unproject=_unproject,
        focal_names=("f",),
        principal_point_names=(),
        doc=__doc__,
        initial=lambda w, h, f: [f, 0.0, 0.0],
        source="BAL",
        cam_ray=_cam_ray,
    )
)
