"""The typed pieces of a `BundleResult`: frozen-field dataclasses with their units.

Each also reads like the dict earlier versions returned (`r["rms_px"]`, `r.get(...)`,
`r.keys()`, `r.items()`, `key in r`), so scripts written against dicts keep working;
`jaxcal._json.to_json` serialises a dataclass as its fields (name -> value). (No `values()`
method: `IntrinsicGroup.values` is a field.)
"""

from __future__ import annotations

import dataclasses

import numpy as np


class _Record:
    """Dict-style read access to a dataclass's fields."""

    def __getitem__(self, key):
        if key not in self.keys():
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key, default=None):
        return getattr(self, key) if key in self.keys() else default

    def keys(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self))

    def items(self):
        return [(k, getattr(self, k)) for k in self.keys()]

    def __contains__(self, key) -> bool:
        return key in self.keys()

    def __iter__(self):
        return iter(self.keys())

    def __len__(self) -> int:
        return len(self.keys())


@dataclasses.dataclass(eq=False)
class PerImage(_Record):
    """Per image: rms_px (n_img,) the RMS reprojection error of its observations in the
    adjustment (px; NaN for an image without any), num_obs (n_img,) their number."""

    rms_px: np.ndarray
    num_obs: np.ndarray


@dataclasses.dataclass(eq=False)
class IntrinsicGroup(_Record):
    """One intrinsic group's free parameters at the solution: camera (its index), names,
    values (the model's units: px for focal length and principal point, unitless
    distortion), sigma (same units, sigma0 included), correlation (unitless), t_stat
    (value / sigma) and warnings (strings: high correlation, insignificant parameter,
    invalid covariance)."""

    camera: int
    names: list
    values: np.ndarray
    sigma: np.ndarray
    correlation: np.ndarray
    t_stat: np.ndarray
    warnings: list


@dataclasses.dataclass(eq=False)
class CheckPointErrors(_Record):
    """Check points triangulated from the adjusted cameras: names (or None), xyz (n, 3) m,
    residuals (n, 3) triangulated - surveyed (m), valid (n,) bool, num_views (n,), and the
    RMSE over the valid ones per axis and in 3-D (m)."""

    names: list | None
    xyz: np.ndarray
    residuals: np.ndarray
    valid: np.ndarray
    num_views: np.ndarray
    rmse_x: float
    rmse_y: float
    rmse_z: float
    rmse_3d: float


@dataclasses.dataclass(eq=False)
class PosteriorCovariance(_Record):
    """What the posterior covariance of a solve keeps (`BundleResult.camera_covariance` and
    `point_covariance` read it): camera_cov_unscaled (n_c, n_c) S^-1 of the camera-side
    unknowns (rad and m for poses, the intrinsics' units; zero on held columns), W (n_obs,
    m, 3) and Vinv (n_pt, 3, 3) the point couplings and inverse point blocks (1/m^2, m^2),
    active (n_pt,) free and estimable points, sigma0_sq (unitless) the variance factor,
    cmask (n_c,) 1 on free columns and redundancy (the conditions minus the unknowns)."""

    camera_cov_unscaled: np.ndarray
    W: np.ndarray
    Vinv: np.ndarray
    active: np.ndarray
    sigma0_sq: float
    cmask: np.ndarray
    redundancy: float

    def camera(self, rows, cols) -> np.ndarray:
        """Unscaled S^-1 at (rows, cols): integer index arrays (broadcast together, as
        `np.ix_` gives them), where the column number n_c is the dump column and reads 0.
        Dense or selected (`ba.selected_inverse.SelectedCovariance`) alike."""
        C = self.camera_cov_unscaled
        rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
        if isinstance(C, np.ndarray):
            n = C.shape[0]
            keep = (rows < n) & (cols < n)
            return np.where(keep, C[np.minimum(rows, n - 1), np.minimum(cols, n - 1)], 0.0)
        return C[rows, cols]

    def camera_diagonal(self) -> np.ndarray:
        """(n_c,) the unscaled variances of the camera-side unknowns."""
        return np.asarray(self.camera_cov_unscaled.diagonal())
