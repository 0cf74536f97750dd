"""Shared test helpers: tree_allclose, finite_difference_jacobian, typical_params, point sets.

Everything here is independent of the code under test (numpy only where possible), so the
tests that use it can fail.
"""

from __future__ import annotations

import math

import jax
import numpy as np

WIDTH, HEIGHT = 640, 480

# Realistic parameters per model (COLMAP order), for a 640 x 480 image. Fisheye focal lengths
# put 90 degrees off-axis (a 180-degree field of view) inside the image width.
_TYPICAL = {
    "SIMPLE_PINHOLE": [500.0, 320.5, 240.25],
    "PINHOLE": [500.0, 510.0, 320.5, 240.25],
    "SIMPLE_RADIAL": [500.0, 320.5, 240.25, -0.12],
    "RADIAL": [500.0, 320.5, 240.25, -0.12, 0.03],
    "OPENCV": [500.0, 505.0, 320.5, 240.25, -0.2, 0.05, 1e-3, -5e-4],
    "FULL_OPENCV": [500.0, 505.0, 320.5, 240.25, -0.2, 0.05, 1e-3, -5e-4, 0.01, 0.02, 0.004, 0.001],
    "OPENCV_FULL14": [500.0, 505.0, 320.5, 240.25, -0.2, 0.05, 1e-3, -5e-4, 0.01, 0.02, 0.004,
                      0.001, 2e-3, -1e-3, 1.5e-3, 5e-4, 0.01, -0.02],
    "OPENCV_FISHEYE": [200.0, 201.0, 320.5, 240.25, 0.05, -0.01, 0.002, -0.0005],
    "FOV": [300.0, 301.0, 320.5, 240.25, 0.9],
    "SIMPLE_RADIAL_FISHEYE": [200.0, 320.5, 240.25, 0.03],
    "RADIAL_FISHEYE": [200.0, 320.5, 240.25, 0.03, -0.004],
    "THIN_PRISM_FISHEYE": [200.0, 201.0, 320.5, 240.25, 0.05, -0.01, 1e-3, -5e-4, 0.002, -0.0005,
                           4e-4, -3e-4],
    "RAD_TAN_THIN_PRISM_FISHEYE": [200.0, 201.0, 320.5, 240.25, 0.05, -0.01, 0.002, -5e-4, 1e-4,
                                   -1e-5, 1e-3, -5e-4, 4e-4, -1e-4, -3e-4, 1e-4],
    "SIMPLE_DIVISION": [300.0, 320.5, 240.25, -0.15],
    "DIVISION": [300.0, 302.0, 320.5, 240.25, -0.15],
    "SIMPLE_FISHEYE": [200.0, 320.5, 240.25],
    "FISHEYE": [200.0, 201.0, 320.5, 240.25],
    "EUCM": [250.0, 251.0, 320.5, 240.25, 0.6, 1.1],
    "EQUIRECTANGULAR": [float(WIDTH), float(HEIGHT)],
    "METASHAPE_FRAME": [500.0, 3.5, -2.25, 0.4, -0.2, -0.15, 0.05, -0.01, 0.001, 2e-4, -4e-4,
                        float(WIDTH), float(HEIGHT)],
    "BAL": [500.0, -0.12, 0.03],
    "BROWN": [500.0, 321.5, 238.75, -0.15, 0.05, -0.01, 2e-4, -4e-4, 0.4, -0.2],
    # xi < 1: the whole 640 x 480 frame lies inside the domain (corners ~110 deg off-axis)
    "MEI": [0.9, 250.0, 252.0, 320.5, 240.25, -0.02, 0.003, 2e-4, -1e-4],
    # f, cx, cy, k2, k3, k4, c, d, e: 190 degrees at ~270 px, the frame corners at ~125 degrees
    "OCAM": [150.0, 320.5, 240.25, -0.3, -0.01, -0.01, 1.0008, 3e-4, -2e-4],
}


def typical_params(model) -> np.ndarray:
    """Plausible parameters for a registered model (a CameraModel or its name)."""
    name = getattr(model, "name", model)
    if name not in _TYPICAL:
        raise KeyError(f"tests/helpers.py has no typical params for {name!r}: add them.")
    return np.array(_TYPICAL[name], dtype=np.float64)


def tree_allclose(a, b, rtol=1e-12, atol=1e-12) -> bool:
    """All leaves of two pytrees have equal structure and are allclose."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(
        np.shape(x) == np.shape(y) and np.allclose(x, y, rtol=rtol, atol=atol) for x, y in zip(la, lb)
    )


def finite_difference_jacobian(f, x, h=1e-6):
    """Central differences of f: R^n -> R^m at x, (m, n), step h * max(1, |x_i|)."""
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for i in range(x.size):
        step = h * max(1.0, abs(x.flat[i]))
        xp, xm = x.copy(), x.copy()
        xp.flat[i] += step
        xm.flat[i] -= step
        cols.append((np.asarray(f(xp)) - np.asarray(f(xm))).ravel() / (2 * step))
    return np.stack(cols, -1)


def points_in_view(rng, n, max_angle_deg, z_range=(0.5, 4.0)):
    """n camera-frame points with off-axis angle uniform in [0, max_angle_deg], random depth."""
    theta = np.deg2rad(rng.uniform(0, max_angle_deg, n))
    phi = rng.uniform(-math.pi, math.pi, n)
    d = rng.uniform(*z_range, n)
    return d[:, None] * np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1
    )


def image_grid(width=WIDTH, height=HEIGHT, n=9):
    """n x n pixel grid spanning the whole image, corners (0, 0) and (w, h) included."""
    u, v = np.meshgrid(np.linspace(0, width, n), np.linspace(0, height, n))
    return np.stack([u.ravel(), v.ravel()], -1)
