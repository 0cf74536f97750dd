"""Coordinate systems of control points and GNSS positions, with pyproj (PROJ).

A block is adjusted in one local Cartesian frame in metres (`LocalFrame`): a projected CRS
(`work_crs`) minus a rounded origin, so that float64 products keep sub-mm precision.

* `parse_crs` reads what GCP files write: ``EPSG:2180``, PROJ strings (``+proj=utm +zone=33
  +datum=WGS84``), WKT, and OpenDroneMap's ``WGS84 UTM 33N`` / ``WGS84 UTM 33S`` (EPSG:326xx /
  327xx). Unknown text raises FormatError with PROJ's reason.
* Axis order is always x-y as pyproj's ``always_xy=True`` has it: easting, northing for projected
  CRSs (also for EPSG:2180, whose official order is northing, easting) and longitude, latitude
  for geographic ones. OpenDroneMap's gcp_list.txt uses the same order.
* `work_crs` is the CRS itself when it is projected in metres, else the WGS 84 UTM zone of the
  block (`pyproj.database.query_utm_crs_info`, zone whose central meridian is nearest).

Heights (`HEIGHT_NOTE`): a 2-D CRS carries the third coordinate through unchanged, whatever it is.
EXIF GPS altitude is ellipsoidal (WGS 84) on some drones and "above sea level" (orthometric, via
an onboard geoid model) on others; surveyed GCP heights are usually orthometric (a national
height system). The difference, the geoid undulation N = h_ellipsoid - H_orthometric (about
30-50 m in Europe), is **not** applied: it needs a geoid grid (e.g. us_nga_egm96_15.tif) that
pyproj usually lacks offline and that jaxcal never downloads. `geoid_undulation_m` returns it
when PROJ has the grid, else None. When GNSS priors and GCPs meet in one block, give the GNSS
heights a sigma that covers N or correct them beforehand.

Map scale: a projected frame is conformal but not length-true: UTM shrinks distances by 0.9996
at the central meridian and stretches them by up to ~1.0010 at the zone edge; EPSG:2180 has
0.9993 at 19 E. `scale_factor` gives the meridional and parallel scale at a position so a report
can state the distortion over the block; heights are not scaled, so a block far from the
central meridian sees a small horizontal/vertical scale mismatch. The frame's y axis is grid
north, which differs from true north by the meridian convergence (about dlon * sin(lat): 1 deg
at 1.4 deg from the UTM central meridian at 45 N); a local east-north-up frame is rotated by that.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re

import numpy as np

from ._errors import FormatError

HEIGHT_NOTE = (
    "heights are carried through unchanged: EXIF GPS altitude is ellipsoidal or 'above sea level' "
    "depending on the drone, GCP heights usually orthometric; the geoid undulation between them "
    "(~30-50 m in Europe) is not applied"
)

_ODM_UTM = re.compile(r"^\s*WGS\s*-?\s*84\s+UTM\s+(\d{1,2})\s*([NS])\s*$", re.IGNORECASE)


def parse_crs(text, path: str | os.PathLike | None = None, line: int | None = None):
    """A pyproj.CRS from ``EPSG:xxxx``, a PROJ string, WKT or ODM's ``WGS84 UTM 16N``.

    A pyproj.CRS passes through. Raises FormatError(path, line, "unknown coordinate system:
    <PROJ's reason>", token=text) otherwise.
    """
    import pyproj

    if isinstance(text, pyproj.CRS):
        return text
    s = str(text).strip()
    where = path if path is not None else "<crs>"
    m = _ODM_UTM.match(s)
    if m:
        zone = int(m.group(1))
        if not 1 <= zone <= 60:
            raise FormatError(where, line, f"unknown coordinate system: UTM zone {zone} is not "
                              f"in 1..60", token=s)
        return pyproj.CRS.from_epsg((32600 if m.group(2).upper() == "N" else 32700) + zone)
    try:
        return pyproj.CRS.from_user_input(s)
    except pyproj.exceptions.CRSError as e:
        reason = str(e)
        inner = re.search(r"proj_create: (.*?)\)?$", reason)
        reason = inner.group(1) if inner else reason
        raise FormatError(where, line, f"unknown coordinate system: {reason}; give EPSG:xxxx, a "
                          f"PROJ string (+proj=...), WKT or 'WGS84 UTM 33N'", token=s) from None


def _crs_label(crs) -> str:
    code = crs.to_authority()
    return f"{code[0]}:{code[1]} ({crs.name})" if code else crs.name


def _utm_for_lonlat(lon: float, lat: float):
    """The WGS 84 UTM CRS whose zone's central meridian is nearest to (lon, lat)."""
    import pyproj
    from pyproj.aoi import AreaOfInterest
    from pyproj.database import query_utm_crs_info

    lon = (float(lon) + 180.0) % 360.0 - 180.0
    found = query_utm_crs_info(datum_name="WGS 84",
                               area_of_interest=AreaOfInterest(lon, lat, lon, lat))
    if not found:
        raise ValueError(f"no WGS 84 UTM zone found for lon={lon}, lat={lat} (UTM covers "
                         f"80 S to 84 N); use a projected CRS for this block.")

    def dist(info):
        cm = -183.0 + 6.0 * (int(info.code) % 100)
        return abs((lon - cm + 180.0) % 360.0 - 180.0)

    return pyproj.CRS.from_epsg(int(min(found, key=dist).code))


def _horizontal(crs):
    """The horizontal part of a (possibly compound) CRS."""
    if crs.is_compound:
        for sub in crs.sub_crs_list:
            if sub.is_projected or sub.is_geographic:
                return sub
    return crs


def _linear_unit(crs) -> float:
    """Metres per unit of a projected CRS's first axis."""
    return float(_horizontal(crs).axis_info[0].unit_conversion_factor)


def scale_factor(crs, lat_deg, lon_deg):
    """(meridional, parallel) map scale of projected `crs` at (lat, lon) degrees, arrays shaped
    like the input (pyproj.Proj.get_factors). Equal for conformal projections (UTM: 0.9996 on
    the central meridian)."""
    import pyproj

    crs = _horizontal(parse_crs(crs))
    if not crs.is_projected:
        raise ValueError(f"scale_factor: {_crs_label(crs)} is not projected; map scale is 1.")
    f = pyproj.Proj(crs).get_factors(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
    return np.asarray(f.meridional_scale), np.asarray(f.parallel_scale)


def geoid_undulation_m(lat_deg, lon_deg):
    """EGM96 geoid undulation N = h_ellipsoid - H_orthometric (m), or None when PROJ lacks the
    grid (us_nga_egm96_15.tif), which is the usual offline case; nothing is downloaded."""
    import warnings

    from pyproj.transformer import TransformerGroup

    with warnings.catch_warnings():  # "best transformation is not available": we say None instead
        warnings.simplefilter("ignore", UserWarning)
        group = TransformerGroup("EPSG:4979", "EPSG:9707", always_xy=True)  # -> WGS 84 + EGM96 height
    if not group.best_available or not group.transformers:
        return None
    lon = np.asarray(lon_deg, float)
    _, _, H = group.transformers[0].transform(lon, np.asarray(lat_deg, float), np.zeros_like(lon))
    return -np.asarray(H)


@dataclasses.dataclass(frozen=True, eq=False)
class LocalFrame:
    """The working Cartesian frame of one block: local = work_crs coordinates - origin (metres).

    crs: the CRS the user's coordinates are in (e.g. the GCP file's); work_crs: a projected CRS in
    metres (crs itself when projected in metres, else the block's WGS 84 UTM zone); origin (3,)
    float64 in work_crs metres. Heights pass through (module docstring, `height_note`); a
    projected CRS in feet has its third coordinate taken as feet too and converted.
    """

    crs: object
    work_crs: object
    origin: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "crs", parse_crs(self.crs))
        object.__setattr__(self, "work_crs", parse_crs(self.work_crs))
        origin = np.asarray(self.origin, np.float64)
        if origin.shape != (3,):
            raise ValueError(f"LocalFrame(origin=...) must have shape (3,), got {origin.shape}.")
        object.__setattr__(self, "origin", origin)
        w = _horizontal(self.work_crs)
        if not w.is_projected or abs(_linear_unit(w) - 1.0) > 1e-12:
            raise ValueError(f"LocalFrame(work_crs=...) must be a projected CRS in metres, got "
                             f"{_crs_label(self.work_crs)}.")
        c = _horizontal(self.crs)
        if not (c.is_projected or c.is_geographic):
            raise ValueError(f"LocalFrame(crs=...) must be geographic or projected, got "
                             f"{_crs_label(self.crs)} ({c.type_name}).")

    # --- construction

    @staticmethod
    def _work_for(crs, lonlat_mean):
        h = _horizontal(crs)
        if h.is_projected and abs(_linear_unit(h) - 1.0) < 1e-12:
            return crs
        return _utm_for_lonlat(*lonlat_mean)

    @classmethod
    def for_points(cls, crs, xyz_in_crs) -> "LocalFrame":
        """The frame of points `xyz_in_crs` (n, 3) given in `crs` (x-y order: lon lat for
        geographic); origin = their centroid in work_crs, rounded to 1 m."""
        import pyproj

        crs = parse_crs(crs)
        xyz = np.asarray(xyz_in_crs, np.float64).reshape(-1, 3)
        if not len(xyz):
            raise ValueError("LocalFrame.for_points: no points.")
        if _horizontal(crs).is_geographic:
            lonlat = xyz[:, :2].mean(0)
        else:
            t = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
            lon, lat = t.transform(*xyz[:, :2].mean(0))
            lonlat = (lon, lat)
        work = cls._work_for(crs, lonlat)
        tmp = cls(crs, work, np.zeros(3))
        return cls(crs, work, np.round(tmp._to_work(xyz).mean(0)))

    @classmethod
    def for_wgs84(cls, lat_deg, lon_deg, h_m) -> "LocalFrame":
        """A frame for WGS 84 positions (e.g. EXIF GPS): crs EPSG:4326, work_crs the UTM zone of
        the mean position, origin their rounded UTM centroid. NaN positions are ignored."""
        lla = np.stack(np.broadcast_arrays(np.asarray(lon_deg, float), np.asarray(lat_deg, float),
                                           np.asarray(h_m, float)), -1).reshape(-1, 3)
        lla = lla[np.all(np.isfinite(lla), 1)]
        if not len(lla):
            raise ValueError("LocalFrame.for_wgs84: no finite positions.")
        return cls.for_points("EPSG:4326", lla)

    # --- transformers (built once per frame)

    @functools.cached_property
    def _fwd(self):
        import pyproj

        return pyproj.Transformer.from_crs(self.crs, self.work_crs, always_xy=True)

    @functools.cached_property
    def _wgs(self):
        import pyproj

        return pyproj.Transformer.from_crs("EPSG:4326", self.work_crs, always_xy=True)

    @functools.cached_property
    def _z_unit(self) -> float:
        h = _horizontal(self.crs)
        return _linear_unit(h) if h.is_projected else 1.0

    def _to_work(self, xyz):
        xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
        x, y, _ = self._fwd.transform(xyz[:, 0], xyz[:, 1], np.zeros(len(xyz)))
        out = np.stack([x, y, xyz[:, 2] * self._z_unit], -1)
        if not np.all(np.isfinite(out[np.all(np.isfinite(xyz), 1)])):
            raise ValueError(f"LocalFrame: coordinates outside the area of {_crs_label(self.crs)} "
                             f"-> {_crs_label(self.work_crs)} (check the CRS and the x-y order).")
        return out

    # --- public conversions

    def to_local(self, xyz_in_crs):
        """(n, 3) coordinates in `crs` -> (n, 3) local metres."""
        return self._to_work(xyz_in_crs) - self.origin

    def from_local(self, local):
        """(n, 3) local metres -> (n, 3) in `crs` (results written back in the GCP CRS)."""
        w = np.asarray(local, np.float64).reshape(-1, 3) + self.origin
        x, y, _ = self._fwd.transform(w[:, 0], w[:, 1], np.zeros(len(w)), direction="INVERSE")
        return np.stack([x, y, w[:, 2] / self._z_unit], -1)

    def from_wgs84(self, lat_deg, lon_deg, h_m):
        """WGS 84 positions (degrees, metres) -> (n, 3) local metres; h passes through."""
        lon, lat, h = (np.asarray(v, np.float64).ravel() for v in
                       np.broadcast_arrays(lon_deg, lat_deg, h_m))
        x, y = self._wgs.transform(lon, lat)
        return np.stack([x, y, h], -1) - self.origin

    def to_wgs84(self, local):
        """(n, 3) local metres -> (lat_deg, lon_deg, h_m) arrays."""
        w = np.asarray(local, np.float64).reshape(-1, 3) + self.origin
        lon, lat = self._wgs.transform(w[:, 0], w[:, 1], direction="INVERSE")
        return np.asarray(lat), np.asarray(lon), w[:, 2].copy()

    def scale_factor(self, lat_deg, lon_deg):
        """(meridional, parallel) map scale of work_crs at (lat, lon): module `scale_factor`."""
        return scale_factor(self.work_crs, lat_deg, lon_deg)

    @property
    def height_note(self) -> str:
        """One line on what happens to heights in this frame."""
        unit = "" if self._z_unit == 1.0 else f" (converted from the CRS unit, x{self._z_unit:g} m)"
        return f"{_crs_label(self.crs)} -> {_crs_label(self.work_crs)}: {HEIGHT_NOTE}{unit}"

    def describe(self) -> dict:
        """A JSON-friendly summary: crs, work_crs (labels and WKT), origin."""
        return {"crs": _crs_label(self.crs), "work_crs": _crs_label(self.work_crs),
                "origin": [float(v) for v in self.origin], "crs_wkt": self.crs.to_wkt(),
                "work_crs_wkt": self.work_crs.to_wkt(), "height_note": self.height_note}
