"""Ground control, check-point and camera-position-prior layouts for a block.

The block area is the rectangle [-width/2, width/2] x [-length/2, length/2] (m), X east, Y north.
"""

from __future__ import annotations

import numpy as np

GCP_LAYOUTS = ("none", "centre", "corners", "corners_centre", "perimeter", "grid")

#: typical camera-position sigmas (m) for `position_prior_sigma_m`
RTK_SIGMA_M = 0.025
GNSS_SIGMA_M = 3.0


def gcp_layout(layout: str, width_m: float, length_m: float, *, n: int = 9,
               inset_m: float = 0.0) -> np.ndarray:
    """Horizontal GCP positions (k, 2) for a named layout.

    layout: "none" (0), "centre" (1, at the block centre), "corners" (4), "corners_centre" (5), "perimeter" (8: corners and
        edge midpoints), "grid" (a regular grid of about `n` points, rounded to a square).
    inset_m: distance of the outer GCPs from the area edge (m).
    """
    if layout not in GCP_LAYOUTS:
        raise ValueError(f"gcp layout {layout!r} is unknown; choose one of {GCP_LAYOUTS}.")
    hx, hy = width_m / 2 - inset_m, length_m / 2 - inset_m
    if hx <= 0 or hy <= 0:
        raise ValueError(f"gcp inset_m={inset_m} leaves no area inside a {width_m} x {length_m} m block.")
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    if layout == "none":
        return np.zeros((0, 2))
    if layout == "centre":
        return np.zeros((1, 2))
    if layout == "corners":
        return corners
    if layout == "corners_centre":
        return np.vstack([corners, [[0.0, 0.0]]])
    if layout == "perimeter":
        mids = np.array([[0.0, -hy], [hx, 0.0], [0.0, hy], [-hx, 0.0]])
        return np.vstack([corners, mids])
    if n < 4:
        raise ValueError(f"gcp grid needs n >= 4, got n={n}.")
    k = max(2, int(round(np.sqrt(n))))
    gx, gy = np.meshgrid(np.linspace(-hx, hx, k), np.linspace(-hy, hy, k))
    return np.column_stack([gx.ravel(), gy.ravel()])


def check_grid(width_m: float, length_m: float, *, n_per_side: int = 6,
               inset_fraction: float = 0.05) -> np.ndarray:
    """Check points (k, 2) on a regular n x n grid covering the block (inset by a fraction)."""
    if n_per_side < 3:
        raise ValueError(f"check grid needs n_per_side >= 3 to fit a paraboloid, got {n_per_side}.")
    hx = width_m / 2 * (1 - 2 * inset_fraction)
    hy = length_m / 2 * (1 - 2 * inset_fraction)
    gx, gy = np.meshgrid(np.linspace(-hx, hx, n_per_side), np.linspace(-hy, hy, n_per_side))
    return np.column_stack([gx.ravel(), gy.ravel()])


def position_prior_sigma(n_images: int, sigma_m: float | None, *,
                         vertical_factor: float = 1.5) -> np.ndarray:
    """(n_images, 3) per-axis sigmas of camera-position priors; inf everywhere for `None`.

    GNSS heights are worse than horizontal positions: sigma_z = vertical_factor * sigma_m.
    """
    if sigma_m is None or not np.isfinite(sigma_m):
        return np.full((n_images, 3), np.inf)
    if sigma_m <= 0:
        raise ValueError(f"position prior sigma must be positive (m), got {sigma_m}.")
    s = np.array([sigma_m, sigma_m, vertical_factor * sigma_m])
    return np.tile(s, (n_images, 1))
