"""Radial-only models (COLMAP SIMPLE_RADIAL, RADIAL): xy_d = xy (1 + k1 r^2 [+ k2 r^4])."""

import jax.numpy as jnp

from ._project import perspective_model
from ._registry import register_model


def _simple_radial(extra, xy):
    """Radial distortion xy_d = xy (1 + k1 r^2), r on the z=1 plane (forward direction)."""
    r2 = jnp.sum(xy * xy)
    return xy * (1 + extra[0] * r2)


def _radial(extra, xy):
    """Radial distortion xy_d = xy (1 + k1 r^2 + k2 r^4), r on the z=1 plane (forward)."""
    r2 = jnp.sum(xy * xy)
    return xy * (1 + extra[0] * r2 + extra[1] * r2 * r2)


SIMPLE_RADIAL = register_model(
    perspective_model("SIMPLE_RADIAL", ("f", "cx", "cy", "k"), _simple_radial, focal_names=("f",))
)
RADIAL = register_model(
    perspective_model("RADIAL", ("f", "cx", "cy", "k1", "k2"), _radial, focal_names=("f",))
)
