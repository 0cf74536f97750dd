"""OpenCV-family perspective models (COLMAP OPENCV, FULL_OPENCV). Parameter order is COLMAP's;
mapping to OpenCV's distCoeffs order lives in jaxcal/io/opencv.py."""

import jax.numpy as jnp

from ._project import perspective_model
from ._registry import register_model


def _opencv(extra, xy):
    """Radial (k1, k2) and decentering (p1, p2) distortion, OpenCV/COLMAP convention:
    x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2), y_d likewise with p1 <-> p2."""
    k1, k2, p1, p2 = extra
    x, y = xy
    r2 = x * x + y * y
    radial = k1 * r2 + k2 * r2 * r2
    return xy + jnp.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                           y * radial + 2 * p2 * x * y + p1 * (r2 + 2 * y * y)])


def _full_opencv(extra, xy):
    """Rational radial (k1..k6), decentering (p1, p2): x_d = x (1+k1 r^2+k2 r^4+k3 r^6) /
    (1+k4 r^2+k5 r^4+k6 r^6) + tangential."""
    k1, k2, p1, p2, k3, k4, k5, k6 = extra
    x, y = xy
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    return jnp.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                      y * radial + 2 * p2 * x * y + p1 * (r2 + 2 * y * y)])


OPENCV = register_model(
    perspective_model("OPENCV", ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"), _opencv)
)
FULL_OPENCV = register_model(
    perspective_model(
        "FULL_OPENCV",
        ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
        _full_opencv,
    )
)
