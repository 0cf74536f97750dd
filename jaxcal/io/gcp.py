"""Ground control / check point files, and attaching them to a BundleProblem.

jaxcal text format (one item per line; ``#`` starts a comment; whitespace separated)::

    # name  X           Y            Z       sigma_xy [sigma_z] [gcp|check|2d]
    GCP01   441024.157  4564001.875  345.169  0.02     0.03
    CHK01   440934.593  4564245.829  350.639  0.02     0.03     check
    GCP02   441102.310  4564120.447  0        0.02              2d
    # name  image           u       v          (observation, pixels)
    GCP01   IMG_1356.jpg    2648.0  2147.0
    CHK01   IMG_1382.jpg    1681.0  1484.0

* A point line has a name, X Y Z (metres or the CRS's units) and sigma (m): one value for all
  three axes or sigma_xy then sigma_z, optionally followed by its role: ``gcp`` (default),
  ``check`` or ``2d``. A check point never enters the adjustment; it is triangulated afterwards
  and compared. A ``2d`` point is horizontal control: its X Y are used, its height is not
  surveyed (Z may be written as 0; its vertical sigma becomes infinite). Any other word in the
  role's place is a FormatError naming the line.
* An observation line has exactly four tokens: point name, image name (as in the COLMAP model;
  matched on the full name, else on the file name, else on the name without extension), u v px.
* Pixels: `read_gcp_file(..., pixel_origin="colmap")` (default) means the centre of the top-left
  pixel is (0.5, 0.5), COLMAP's convention; ``"opencv"`` means (0, 0) and adds 0.5 on reading.
* An optional first line ``CRS <text>`` names the coordinate system (`jaxcal.io.crs.parse_crs`).

OpenDroneMap ``gcp_list.txt`` (`read_odm_gcp_list`): first line the coordinate system (a PROJ
string, ``EPSG:xxxx`` or ``WGS84 UTM 16N``), then ``geo_x geo_y geo_z im_x im_y image_name
[gcp_name] [extras...]``. Rows without a gcp_name are one point when their X Y agree within
1 mm; heights (or, for named points, coordinates) that differ by less than 1 m are replaced by
their median with a warning, 1 m or more is an error. ODM pixel coordinates are OpenSfM's,
top-left pixel centre at (0, 0), so 0.5 is added by default.

OpenSfM ``ground_control_points.json`` (`read_opensfm_gcp`): WGS 84 latitude / longitude /
altitude, observations in OpenSfM normalized image coordinates (origin at the image centre,
divided by max(w, h)); pixel (COLMAP origin) = n * max(w, h) + (w / 2, h / 2).

Metashape markers XML (`read_metashape_markers`): ``chunk/markers/marker`` (id, label,
``reference x y z enabled``; enabled="false" marks a check point), ``chunk/cameras/camera``
(id -> label) and ``chunk/frames/frame/markers/marker[marker_id]/location`` (camera_id, x, y,
pinned); the chunk's ``<reference>`` WKT is the CRS. Only pinned (measured) locations are used
unless `include_unpinned`. Metashape pixels have the top-left pixel centre at (0.5, 0.5).

Coordinates: `ControlPoints.xyz` stays in the file's CRS, in pyproj's x-y order (easting
northing, or longitude latitude for a geographic CRS). `attach_control` converts to the local
metric frame (`jaxcal.io.crs.LocalFrame`) when the CRS is geographic (or not in metres) or when a
frame is given; a projected CRS in metres is only shifted to a local origin
(`BundleProblem.origin`, added back on export), because UTM-size numbers (1e5 to 1e6 m) lose
precision in float64 products. Heights pass through unchanged (`jaxcal.io.crs.HEIGHT_NOTE`).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from .crs import LocalFrame, parse_crs

# The readers and the attach step live in their own modules; their public names stay importable
# from here, where the file formats are described.
from .gcp_attach import attach_control as attach_control
from .gcp_attach import attach_position_priors as attach_position_priors
from .gcp_attach import control_pixels as control_pixels
from .gcp_attach import transform_problem as transform_problem
from .gcp_readers import ROLES as ROLES
from .gcp_readers import ZERO_HEIGHTS_WARNING as ZERO_HEIGHTS_WARNING
from .gcp_readers import check_pixels as check_pixels
from .gcp_readers import read_control_file as read_control_file
from .gcp_readers import read_gcp_file as read_gcp_file
from .gcp_readers import read_metashape_markers as read_metashape_markers
from .gcp_readers import read_odm_gcp_list as read_odm_gcp_list
from .gcp_readers import read_opensfm_gcp as read_opensfm_gcp


@dataclasses.dataclass(frozen=True, eq=False)
class ControlPoints:
    """Surveyed points and their image observations.

    names (n,), xyz (n, 3) in `crs` (x-y order as pyproj's always_xy: lon lat h for a geographic
    CRS), sigma (n, 3) m, is_check (n,) bool; observations: obs_point (k,) index into names,
    obs_image_name (k,), obs_pixels (k, 2) in COLMAP's pixel origin (top-left pixel centre at
    (0.5, 0.5)), or OpenSfM normalized coordinates when `pixels_normalized`; obs_line (k,) the
    1-based source line of each observation (0 when the format has no lines).
    crs: the coordinate-system text as written (None when the file names none; `crs_obj` is the
    parsed pyproj.CRS); source: the file read; warnings: one line per oddity and what was done.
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

    @functools.cached_property
    def crs_obj(self):
        """The parsed pyproj.CRS, or None when no CRS was given."""
        return None if self.crs is None else parse_crs(self.crs, self.source or None)

    def local_frame(self) -> LocalFrame:
        """`LocalFrame.for_points(crs_obj, xyz)`: the frame `attach_control` uses by default."""
        if self.crs_obj is None:
            raise ValueError(f"ControlPoints from {self.source or '<memory>'} name no CRS; "
                             f"a LocalFrame needs one (add a 'CRS EPSG:xxxx' line).")
        return LocalFrame.for_points(self.crs_obj, self.xyz)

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

