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

import functools
import json
import os
import re
from pathlib import Path

import numpy as np

from ..model.control import ControlPoints as _ControlPointsData
from ._errors import FormatError
from .crs import LocalFrame, _horizontal, parse_crs

# The attach step and the parsing helpers live in their own modules; their public names stay
# importable from here, where the file formats are described.
from .gcp_attach import attach_control as attach_control
from .gcp_attach import attach_position_priors as attach_position_priors
from .gcp_attach import control_pixels as control_pixels
from .gcp_attach import transform_problem as transform_problem
from .gcp_parse import (_fmt, _is_number, _is_number_row, _kids, _lookup, _merge_rows, _num,
                        _opensfm_pixels, _pixel_shift, _sigma_rows, _xml_tree)
from .gcp_parse import check_pixels as check_pixels

#: role words of the jaxcal text format (module docstring)
ROLES = ("gcp", "check", "2d")

#: start of read_odm_gcp_list's warning about all-zero heights (jaxcal.block.control replaces it)
ZERO_HEIGHTS_WARNING = "GCP heights are exactly 0"


class ControlPoints(_ControlPointsData):
    """`jaxcal.model.ControlPoints` (its fields and copies) with its CRS text read by pyproj:
    what every reader here returns and `attach_control` expects."""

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



def read_gcp_file(path: str | os.PathLike, *, pixel_origin: str = "colmap") -> ControlPoints:
    """Read the jaxcal GCP/check-point text format (module docstring). Raises FormatError."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "GCP file does not exist")
    shift = _pixel_shift(pixel_origin)
    names, xyz, sigma, check, flat, crs = [], [], [], [], [], None
    obs = []
    for ln, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()
        if tok[0].upper() == "CRS" and not names and not obs:
            crs = line[3:].strip()
            parse_crs(crs, path, ln)
            continue
        if len(tok) == 4:
            obs.append((ln, tok[0], tok[1], _num(path, ln, tok[2], "u (px)") + shift,
                        _num(path, ln, tok[3], "v (px)") + shift))
            continue
        kind = "gcp"
        if tok[-1].lower() in ROLES:
            kind = tok[-1].lower()
            tok = tok[:-1]
        elif (len(tok) == 7 or (len(tok) == 6 and tok[-1][:1].isalpha())) and not _is_number(tok[-1]):
            raise FormatError(path, ln, f"point {tok[0]!r}: unknown role {tok[-1]!r}; the word after "
                              f"the sigmas must be one of {', '.join(ROLES)} (or nothing: gcp)",
                              token=tok[-1])
        if len(tok) not in (5, 6):
            raise FormatError(path, ln, "expected 'name X Y Z sigma [sigma_z] [gcp|check|2d]' (5-7 "
                              "tokens) or an observation 'name image u v' (4 tokens)", token=raw.strip())
        if tok[0] in names:
            raise FormatError(path, ln, f"point {tok[0]!r} is defined twice")
        vals = [_num(path, ln, t, w) for t, w in zip(tok[1:], ("X", "Y", "Z", "sigma", "sigma_z"))]
        s_xy = vals[3]
        s_z = vals[4] if len(vals) == 5 else s_xy
        if not (s_xy > 0 and s_z > 0):
            raise FormatError(path, ln, f"point {tok[0]!r}: sigma must be > 0 m", token=str(min(s_xy, s_z)))
        names.append(tok[0])
        xyz.append(vals[:3])
        sigma.append((s_xy, s_xy, s_z))
        check.append(kind == "check")
        flat.append(kind == "2d")
    idx = {n: i for i, n in enumerate(names)}
    obs_point, obs_img, obs_px, obs_ln = [], [], [], []
    for ln, name, image, u, v in obs:
        if name not in idx:
            raise FormatError(path, ln, f"observation of point {name!r}, which no point line defines "
                              f"(points: {names[:10]})", token=name)
        obs_point.append(idx[name])
        obs_img.append(image)
        obs_px.append((u, v))
        obs_ln.append(ln)
    if not names:
        raise FormatError(path, None, "no control points defined")
    return ControlPoints(tuple(names), np.asarray(xyz, np.float64).reshape(-1, 3),
                         np.asarray(sigma, np.float64).reshape(-1, 3), np.asarray(check, bool),
                         np.asarray(obs_point, np.int64), tuple(obs_img),
                         np.asarray(obs_px, np.float64).reshape(-1, 2), crs,
                         obs_line=np.asarray(obs_ln, np.int64), source=str(path),
                         sigma_given=True, is_2d=np.asarray(flat, bool))


def read_odm_gcp_list(path: str | os.PathLike, *, sigma_m: float = 0.05, sigma_z_m: float | None = None,
                      pixel_origin: str = "opencv") -> ControlPoints:
    """Read an OpenDroneMap gcp_list.txt (module docstring); every GCP gets sigma `sigma_m`
    (and `sigma_z_m` vertically, default the same). Points stay in the file's CRS (lon lat alt
    for a geographic one). Raises FormatError naming line and token."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "gcp_list.txt does not exist")
    shift = _pixel_shift(pixel_origin)
    lines = path.read_text(encoding="utf-8").splitlines()
    first = next((i for i, s in enumerate(lines) if s.strip() and not s.strip().startswith("#")), None)
    if first is None:
        raise FormatError(path, 1, "empty file: the first line must name the coordinate system")
    crs = lines[first].strip()
    if _is_number_row(crs):
        raise FormatError(path, first + 1, "first line must be the coordinate system (a PROJ string, "
                          "EPSG:xxxx or 'WGS84 UTM 16N'), got a data row", token=crs[:60])
    crs_obj = parse_crs(crs, path, first + 1)
    geographic = _horizontal(crs_obj).is_geographic
    deg = 1.0 / 111320.0  # degrees per metre of latitude, for tolerances in a geographic CRS
    xy_tol = 1e-3 * (deg if geographic else 1.0)
    xy_unit = "deg" if geographic else "m"
    tol = (xy_tol, xy_tol, 1e-3)
    limit = (1.0 * (deg if geographic else 1.0),) * 2 + (1.0,)
    groups, named = [], {}  # groups: [name or None, [(line, xyz)]]
    obs_point, obs_img, obs_px, obs_ln = [], [], [], []
    for ln0, raw in enumerate(lines[first + 1:], first + 2):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.split()
        if len(tok) < 6:
            raise FormatError(path, ln0, "expected 'geo_x geo_y geo_z im_x im_y image_name "
                              "[gcp_name] [extras...]'", token=s[:80])
        gx, gy, gz = (_num(path, ln0, t, w) for t, w in zip(tok[:3], ("geo_x", "geo_y", "geo_z")))
        u, v = _num(path, ln0, tok[3], "im_x (px)"), _num(path, ln0, tok[4], "im_y (px)")
        name = tok[6] if len(tok) > 6 else None
        if name is not None:
            g = named.setdefault(name, len(groups))
            if g == len(groups):
                groups.append([name, []])
        else:
            g = next((i for i, (nm, rows) in enumerate(groups) if nm is None
                      and abs(rows[0][1][0] - gx) <= xy_tol and abs(rows[0][1][1] - gy) <= xy_tol), None)
            if g is None:
                g = len(groups)
                groups.append([None, []])
        groups[g][1].append((ln0, (gx, gy, gz)))
        obs_point.append(g)
        obs_img.append(tok[5])
        obs_px.append((u + shift, v + shift))
        obs_ln.append(ln0)
    if not groups:
        raise FormatError(path, None, "no GCP rows after the coordinate-system line")
    names, xyz, warnings = [], [], []
    used = {nm for nm, _ in groups if nm is not None}
    counter = 0
    for nm, rows in groups:
        if nm is None:
            counter += 1
            while f"gcp{counter}" in used:
                counter += 1
            nm = f"gcp{counter}"
            x0, y0 = rows[0][1][:2]
            label, axes = f"{nm} ({_fmt(x0)}, {_fmt(y0)})", ((2, "heights"),)
        else:
            label, axes = nm, ((0, "X"), (1, "Y"), (2, "heights"))
        p, w = _merge_rows(path, label, rows, axes, tol, limit, (xy_unit, xy_unit, "m"))
        names.append(nm)
        xyz.append(p)
        if w:
            warnings.append(w)
    xyz = np.asarray(xyz, np.float64)
    if np.all(xyz[:, 2] == 0.0):
        warnings.append(f"all {len(names)} {ZERO_HEIGHTS_WARNING}: they look unsurveyed (2-D "
                        f"points); jaxcal.block.control.detect_2d_control takes them as 2-D control, "
                        f"or give them a large vertical sigma, e.g. --gcp-sigma 0.05 1000 "
                        f"(ControlPoints.with_sigma(0.05, 1000.0))")
    return ControlPoints(tuple(names), xyz, _sigma_rows(len(names), sigma_m, sigma_z_m),
                         np.zeros(len(names), bool), np.asarray(obs_point, np.int64), tuple(obs_img),
                         np.asarray(obs_px, np.float64).reshape(-1, 2), crs,
                         obs_line=np.asarray(obs_ln, np.int64), source=str(path), warnings=tuple(warnings),
                         sigma_given=False)


def read_opensfm_gcp(path: str | os.PathLike, *, image_sizes: dict | None = None, sigma_m: float = 0.05,
                     sigma_z_m: float | None = None) -> ControlPoints:
    """Read OpenSfM's ground_control_points.json (module docstring). Positions (WGS 84) stay
    lon lat alt with crs "EPSG:4326". With `image_sizes` {image name: (w, h)} the normalized
    observations become pixels (COLMAP origin); an image missing from it drops its observations
    with a warning. Without it they stay normalized (`pixels_normalized`) and `attach_control`
    converts them with the problem's camera sizes. Points without a position are skipped with a
    warning; a point without altitude gets z = 0 and is 2-D (`ControlPoints.is_2d`). The file
    states no accuracies: sigma `sigma_m` (`sigma_z_m` vertically), sigma_given False."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "ground_control_points.json does not exist")
    text = path.read_text(encoding="utf-8")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(path, e.lineno, f"not valid JSON: {e.msg}") from None
    points = data.get("points") if isinstance(data, dict) else None
    if not isinstance(points, list):
        raise FormatError(path, 1, "expected an object with a 'points' list (OpenSfM "
                          "ground_control_points.json)")
    # the k-th "shot_id" key in the text is the k-th observation in file order
    shot_lines = [text.count("\n", 0, m.start()) + 1 for m in re.finditer(r'"shot_id"\s*:', text)]
    n_obs = sum(len(p.get("observations", []) or []) for p in points if isinstance(p, dict))
    if len(shot_lines) != n_obs:
        shot_lines = [0] * n_obs
    names, xyz, sigma, flat, warnings = [], [], [], [], []
    obs_point, obs_img, obs_px, obs_ln = [], [], [], []
    k = -1
    for j, p in enumerate(points):
        if not isinstance(p, dict) or "id" not in p:
            raise FormatError(path, None, f"points[{j}] has no 'id'")
        pid = str(p["id"])
        obs = p.get("observations", []) or []
        first_ln = shot_lines[k + 1] if obs else 0
        pos = p.get("position")
        if not isinstance(pos, dict) or "latitude" not in pos or "longitude" not in pos:
            k += len(obs)
            warnings.append(f"point {pid!r} (near line {first_ln}) has no position (latitude, "
                            f"longitude); skipped its {len(obs)} observations")
            continue
        lat = _num(path, first_ln or None, pos["latitude"], f"point {pid!r} latitude")
        lon = _num(path, first_ln or None, pos["longitude"], f"point {pid!r} longitude")
        sz = sigma_m if sigma_z_m is None else sigma_z_m
        flat.append(pos.get("altitude") is None)
        if flat[-1]:
            alt = 0.0
            warnings.append(f"point {pid!r} has no altitude: taken as a 2-D point (z = 0, not used)")
        else:
            alt = _num(path, first_ln or None, pos["altitude"], f"point {pid!r} altitude")
        g = len(names)
        names.append(pid)
        xyz.append((lon, lat, alt))
        sigma.append((sigma_m, sigma_m, sz))
        for o in obs:
            k += 1
            ln = shot_lines[k]
            proj = o.get("projection")
            if not isinstance(proj, list) or len(proj) != 2 or "shot_id" not in o:
                raise FormatError(path, ln or None, f"point {pid!r}: an observation needs "
                                  f"'shot_id' and 'projection' [x, y]", token=str(o)[:80])
            uv = (_num(path, ln or None, proj[0], "projection x"), _num(path, ln or None, proj[1], "projection y"))
            shot = str(o["shot_id"])
            if image_sizes is not None:
                size = _lookup(image_sizes, shot)
                if size is None:
                    warnings.append(f"line {ln}: image {shot!r} has no size in image_sizes; "
                                    f"skipped the observation of point {pid!r}")
                    continue
                uv = tuple(_opensfm_pixels(uv, *size))
            obs_point.append(g)
            obs_img.append(shot)
            obs_px.append(uv)
            obs_ln.append(ln)
    if not names:
        raise FormatError(path, None, "no ground control point has a position")
    if not (sigma_m > 0 and (sigma_z_m is None or sigma_z_m > 0)):
        raise ValueError(f"sigma_m={sigma_m}, sigma_z_m={sigma_z_m} must be > 0 m.")
    return ControlPoints(tuple(names), np.asarray(xyz, np.float64), np.asarray(sigma, np.float64),
                         np.zeros(len(names), bool), np.asarray(obs_point, np.int64), tuple(obs_img),
                         np.asarray(obs_px, np.float64).reshape(-1, 2), "EPSG:4326",
                         obs_line=np.asarray(obs_ln, np.int64), source=str(path),
                         warnings=tuple(warnings), pixels_normalized=image_sizes is None,
                         sigma_given=False, is_2d=np.asarray(flat, bool))


def read_metashape_markers(path: str | os.PathLike, *, sigma_m: float = 0.05, sigma_z_m: float | None = None,
                           include_unpinned: bool = False) -> ControlPoints:
    """Read a Metashape markers XML (module docstring): markers with a reference position become
    points (reference enabled="false" -> check point), pinned locations become observations
    (camera id -> camera label). Markers without a reference are skipped with a warning; a
    reference without z is a 2-D point (`ControlPoints.is_2d`). Marker accuracies are not read:
    sigma `sigma_m` (`sigma_z_m` vertically), sigma_given False."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "Metashape XML does not exist")
    doc = _kids(_xml_tree(path), "document")
    chunks = [c for d in doc for c in _kids(d, "chunk")]
    if len(chunks) != 1:
        raise FormatError(path, 1, f"expected one <document><chunk>, found {len(chunks)} chunks; "
                          f"export the markers of one chunk")
    chunk = chunks[0]
    crs = None
    for ref in _kids(chunk, "reference"):
        text = "".join(ref[4]).strip()
        if text:
            parse_crs(text, path, ref[2])
            crs = text
    cameras = {c[1].get("id"): c[1].get("label") for cs in _kids(chunk, "cameras")
               for c in _kids(cs, "camera")}
    names, xyz, sigma, check, flat, warnings, index = [], [], [], [], [], [], {}
    sz_default = sigma_m if sigma_z_m is None else sigma_z_m
    for ms in _kids(chunk, "markers"):
        for m in _kids(ms, "marker"):
            mid, label = m[1].get("id"), m[1].get("label", m[1].get("id"))
            refs = [r for r in _kids(m, "reference") if "x" in r[1] and "y" in r[1]]
            if not refs:
                warnings.append(f"line {m[2]}: marker {label!r} has no reference position; skipped")
                continue
            r = refs[0]
            vals = [_num(path, r[2], r[1].get(a, "0"), f"marker {label!r} {a}") for a in ("x", "y", "z")]
            if "z" not in r[1]:
                warnings.append(f"line {r[2]}: marker {label!r} has no z: taken as a 2-D point "
                                f"(z = 0, not used)")
            index[mid] = len(names)
            names.append(label)
            xyz.append(vals)
            sigma.append((sigma_m, sigma_m, sz_default))
            flat.append("z" not in r[1])
            check.append(r[1].get("enabled", "true").lower() == "false")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise FormatError(path, None, f"marker labels {dup} are used twice; rename them in Metashape")
    obs_point, obs_img, obs_px, obs_ln = [], [], [], []
    unpinned = 0
    for fs in _kids(chunk, "frames"):
        for fr in _kids(fs, "frame"):
            for ms in _kids(fr, "markers"):
                for m in _kids(ms, "marker"):
                    g = index.get(m[1].get("marker_id"))
                    if g is None:
                        continue
                    for loc in _kids(m, "location"):
                        a, ln = loc[1], loc[2]
                        if a.get("pinned", "false").lower() != "true" and not include_unpinned:
                            unpinned += 1
                            continue
                        cam = cameras.get(a.get("camera_id"))
                        if cam is None:
                            raise FormatError(path, ln, f"marker location on camera_id "
                                              f"{a.get('camera_id')!r}, which <cameras> does not list",
                                              token=a.get("camera_id"))
                        obs_point.append(g)
                        obs_img.append(cam)
                        obs_px.append((_num(path, ln, a.get("x", ""), "x (px)"),
                                       _num(path, ln, a.get("y", ""), "y (px)")))
                        obs_ln.append(ln)
    if unpinned:
        warnings.append(f"skipped {unpinned} unpinned marker locations (Metashape's projections, "
                        f"not measurements); include_unpinned=True keeps them")
    if not names:
        raise FormatError(path, None, "no marker has a reference position")
    return ControlPoints(tuple(names), np.asarray(xyz, np.float64), np.asarray(sigma, np.float64),
                         np.asarray(check, bool), np.asarray(obs_point, np.int64), tuple(obs_img),
                         np.asarray(obs_px, np.float64).reshape(-1, 2), crs,
                         obs_line=np.asarray(obs_ln, np.int64), source=str(path), warnings=tuple(warnings),
                         sigma_given=False, is_2d=np.asarray(flat, bool))


def read_control_file(path: str | os.PathLike, **kwargs) -> ControlPoints:
    """Read any supported control file: ``.json`` -> `read_opensfm_gcp`, ``.xml`` ->
    `read_metashape_markers`; otherwise told apart by the first data line: a jaxcal point line
    (name X Y Z sigma ...) or ``CRS ...`` -> `read_gcp_file`; anything else (a coordinate-system
    line) -> `read_odm_gcp_list`. Keyword arguments go to the chosen reader."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "GCP file does not exist")
    suffix = path.suffix.lower()
    if suffix == ".json":
        return read_opensfm_gcp(path, **kwargs)
    if suffix == ".xml":
        return read_metashape_markers(path, **kwargs)
    first = ""
    for raw in path.read_text(encoding="utf-8").splitlines():
        first = raw.split("#", 1)[0].strip()
        if first:
            break
    tok = first.split()
    jaxcal_fmt = bool(tok) and (tok[0].upper() == "CRS" or (len(tok) in (5, 6, 7) and _is_number_row(" ".join(tok[1:4]))))
    return (read_gcp_file if jaxcal_fmt else read_odm_gcp_list)(path, **kwargs)
