"""Terrain surfaces for the simulator: height z(x, y) in metres over a local ENU frame.

World frame of the simulator: X east, Y north, Z up (m), block centred at the origin.
"""

from __future__ import annotations

import dataclasses

import numpy as np

KINDS = ("flat", "plane", "undulating")


@dataclasses.dataclass(frozen=True)
class Terrain:
    """A smooth ground surface.

    kind: "flat" (z = base_m), "plane" (z = base_m + slope_x * x + slope_y * y, slopes in m/m),
        "undulating" (z = base_m + amplitude_m * sin(2 pi x / wavelength_m) * cos(2 pi y /
        wavelength_m), a gentle hill-and-valley pattern).
    """

    kind: str = "flat"
    base_m: float = 0.0
    slope_x: float = 0.0
    slope_y: float = 0.0
    amplitude_m: float = 0.0
    wavelength_m: float = 200.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Terrain(kind={self.kind!r}) must be one of {KINDS}.")
        if self.kind == "undulating" and not self.wavelength_m > 0:
            raise ValueError(f"Terrain(wavelength_m=...) must be positive, got {self.wavelength_m}.")

    def height(self, x, y) -> np.ndarray:
        """Ground height (m) at horizontal positions x, y (m, broadcast)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        z = np.full(np.broadcast(x, y).shape, float(self.base_m))
        if self.kind == "plane":
            z = z + self.slope_x * x + self.slope_y * y
        elif self.kind == "undulating":
            k = 2 * np.pi / self.wavelength_m
            z = z + self.amplitude_m * np.sin(k * x) * np.cos(k * y)
        return z

    def points(self, xy) -> np.ndarray:
        """(n, 3) points on the surface from (n, 2) horizontal positions."""
        xy = np.asarray(xy, float)
        return np.column_stack([xy, self.height(xy[:, 0], xy[:, 1])])
