"""ControlPoints: surveyed points and their image observations, as control files describe them.

The data only: names, coordinates in the file's CRS, sigmas, roles and the observations by
image name. Interpreting the CRS text needs pyproj and the reader's error conventions, so it
lives in `jaxcal.io`: `jaxcal.io.gcp.ControlPoints` (what every reader returns) is this class
plus `crs_obj` and `local_frame()`; `jaxcal.io.gcp.attach_control` ties either to a
`BundleProblem`.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class ControlPoints:
    """Surveyed points and their image observations.

    names (n,), xyz (n, 3) in `crs` (x-y order as pyproj's always_xy: lon lat h for a geographic
    CRS), sigma (n, 3) m, is_check (n,) bool; observations: obs_point (k,) index into names,
    obs_image_name (k,), obs_pixels (k, 2) in COLMAP's pixel origin (top-left pixel centre at
    (0.5, 0.5)), or OpenSfM normalized coordinates when `pixels_normalized`; obs_line (k,) the
    1-based source line of each observation (0 when the format has no lines).
    crs: the coordinate-system text as written (None when the file names none; reading it is
    io's job: `jaxcal.io.gcp.ControlPoints.crs_obj`); source: the file read; warnings: one
    line per oddity and what was done.
    sigma_given: whether the file itself states the coordinate accuracies (False when `sigma`
    is a reader's default or the caller's value, e.g. ODM gcp_list.txt). is_2d (n,) bool: True
    for horizontal control whose height is not surveyed (None on construction means none);
    such a point's vertical sigma is always inf, so no adjustment or fit uses its Z.
    """

    names: tuple[str, ...]
    xyz: np.ndarray
    sigma: np.ndarray
    is_check: np.ndarray
    obs_point: np.ndarray
    obs_image_name: tuple[str, ...]
    obs_pixels: np.ndarray
    crs: str | None = None
    obs_line: np.ndarray | None = None
    source: str = ""
    warnings: tuple[str, ...] = ()
    pixels_normalized: bool = False
    sigma_given: bool = True
    is_2d: np.ndarray | None = None

    def __post_init__(self):
        if self.obs_line is None:
            object.__setattr__(self, "obs_line", np.zeros(len(self.obs_point), np.int64))
        object.__setattr__(self, "obs_line", np.asarray(self.obs_line, np.int64))
        n = len(self.names)
        is_2d = np.zeros(n, bool) if self.is_2d is None else np.asarray(self.is_2d, bool).reshape(-1)
        if is_2d.shape != (n,):
            raise ValueError(f"ControlPoints(is_2d=...) must have one entry per point ({n}), got "
                             f"shape {np.shape(self.is_2d)}.")
        object.__setattr__(self, "is_2d", is_2d)
        if is_2d.any():
            # the invariant that lets every consumer ignore an unsurveyed height by its weight
            sigma = np.array(self.sigma, np.float64)
            sigma[is_2d, 2] = np.inf
            object.__setattr__(self, "sigma", sigma)

    def as_check(self, names=None) -> "ControlPoints":
        """A copy with points `names` (all when None) marked as check points."""
        chk = np.array([names is None or n in names for n in self.names]) | self.is_check
        return dataclasses.replace(self, is_check=chk)

    def with_sigma(self, sigma_xy_m: float, sigma_z_m: float | None = None) -> "ControlPoints":
        """A copy with every point's sigma (m) replaced (sigma_z defaults to sigma_xy; 2-D points
        keep an infinite sigma_z)."""
        sz = sigma_xy_m if sigma_z_m is None else sigma_z_m
        if not (sigma_xy_m > 0 and sz > 0):
            raise ValueError(f"with_sigma(sigma_xy_m={sigma_xy_m}, sigma_z_m={sigma_z_m}) must be > 0.")
        sigma = np.tile(np.array([sigma_xy_m, sigma_xy_m, sz], np.float64), (len(self.names), 1))
        return dataclasses.replace(self, sigma=sigma)

    def subset(self, names) -> "ControlPoints":
        """A copy with only points `names` (in this object's order) and their observations."""
        want = set(names)
        unknown = sorted(want - set(self.names))
        if unknown:
            raise ValueError(f"subset(names=...): unknown points {unknown}; points are "
                             f"{list(self.names)[:20]}")
        keep = np.array([n in want for n in self.names], bool)
        new_index = np.cumsum(keep) - 1
        ok = keep[self.obs_point] if len(self.obs_point) else np.zeros(0, bool)
        return dataclasses.replace(
            self, names=tuple(n for n, k in zip(self.names, keep) if k), xyz=self.xyz[keep],
            sigma=self.sigma[keep], is_check=self.is_check[keep], is_2d=self.is_2d[keep],
            obs_point=new_index[self.obs_point[ok]].astype(np.int64),
            obs_image_name=tuple(n for n, k in zip(self.obs_image_name, ok) if k),
            obs_pixels=self.obs_pixels[ok], obs_line=self.obs_line[ok])
