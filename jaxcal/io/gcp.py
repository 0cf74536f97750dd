"""Ground control / check point files, and attaching them to a BundleProblem.

jaxcal text format (one item per line; ``#`` starts a comment; whitespace separated)::

    # name  X           Y            Z       sigma_xy [sigma_z] [gcp|check]
    GCP01   441024.157  4564001.875  345.169  0.02     0.03
    CHK01   440934.593  4564245.829  350.639  0.02     0.03     check
    # name  image           u       v          (observation, pixels)
    GCP01   IMG_1356.jpg    2648.0  2147.0
    CHK01   IMG_1382.jpg    1681.0  1484.0

* A point line has a name, X Y Z (metres or the CRS's units) and sigma (m): one value for all
  three axes or sigma_xy then sigma_z, optionally followed by ``gcp`` (default) or ``check``.
  A check point never enters the adjustment; it is triangulated afterwards and compared.
* An observation line has exactly four tokens: point name, image name (as in the COLMAP model;
  matched on the full name, else on the file name), u v in pixels.
* Pixels: `read_gcp_file(..., pixel_origin="colmap")` (default) means the centre of the top-left
  pixel is (0.5, 0.5), COLMAP's convention; ``"opencv"`` means (0, 0) and adds 0.5 on reading.
* An optional first line ``CRS <text>`` records the coordinate system (kept, not interpreted).

OpenDroneMap ``gcp_list.txt`` (`read_odm_gcp_list`): first line the coordinate system (a PROJ
string, ``EPSG:xxxx`` or ``WGS84 UTM 16N``), then ``geo_x geo_y geo_z im_x im_y image_name
[gcp_name] [extras...]``. Lines without a gcp_name are grouped by identical coordinates.
ODM pixel coordinates are OpenSfM's, top-left pixel centre at (0, 0), so 0.5 is added by default.
Geographic CRSs (EPSG:4326, +proj=longlat) are converted to a local east-north-up frame in metres
(WGS84, origin at the first point, tangent plane); projected CRSs are kept in their own units.

Georeferenced coordinates (UTM: 1e5 to 1e6 m) lose precision in float64 products, so
`attach_control` moves them to a local origin (`BundleProblem.origin`, added back on export).
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import numpy as np

from ..geometry.similarity import umeyama
from ..geometry.triangulate import triangulate_rays
from ._errors import FormatError


@dataclasses.dataclass(frozen=True, eq=False)
class ControlPoints:
    """Surveyed points and their image observations.

    names (n,), xyz (n, 3) in `crs` units, sigma (n, 3) m, is_check (n,) bool;
    observations: obs_point (k,) index into names, obs_image_name (k,), obs_pixels (k, 2) in
    COLMAP's pixel origin (top-left pixel centre at (0.5, 0.5)). enu_origin_llh: (lat, lon, h)
    of the local ENU frame when a geographic CRS was converted, else None.
    """

    names: tuple[str, ...]
    xyz: np.ndarray
    sigma: np.ndarray
    is_check: np.ndarray
    obs_point: np.ndarray
    obs_image_name: tuple[str, ...]
    obs_pixels: np.ndarray
    crs: str | None = None
    enu_origin_llh: tuple[float, float, float] | None = None

    def as_check(self, names=None) -> "ControlPoints":
        """A copy with points `names` (all when None) marked as check points."""
        chk = np.array([names is None or n in names for n in self.names]) | self.is_check
        return dataclasses.replace(self, is_check=chk)


def _num(path, ln, tok, what):
    try:
        v = float(tok)
    except ValueError:
        raise FormatError(path, ln, f"expected a number for {what}", token=tok) from None
    if not np.isfinite(v):
        raise FormatError(path, ln, f"{what} must be finite", token=tok)
    return v


def read_gcp_file(path: str | os.PathLike, *, pixel_origin: str = "colmap") -> ControlPoints:
    """Read the jaxcal GCP/check-point text format (module docstring). Raises FormatError."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "GCP file does not exist")
    shift = _pixel_shift(pixel_origin)
    names, xyz, sigma, check, crs = [], [], [], [], None
    obs = []
    for ln, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()
        if tok[0].upper() == "CRS" and not names and not obs:
            crs = line[3:].strip()
            continue
        if len(tok) == 4:
            obs.append((ln, tok[0], tok[1], _num(path, ln, tok[2], "u (px)") + shift,
                        _num(path, ln, tok[3], "v (px)") + shift))
            continue
        kind = "gcp"
        if tok[-1].lower() in ("gcp", "check"):
            kind = tok[-1].lower()
            tok = tok[:-1]
        if len(tok) not in (5, 6):
            raise FormatError(path, ln, "expected 'name X Y Z sigma [sigma_z] [gcp|check]' (5-7 "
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
    idx = {n: i for i, n in enumerate(names)}
    obs_point, obs_img, obs_px = [], [], []
    for ln, name, image, u, v in obs:
        if name not in idx:
            raise FormatError(path, ln, f"observation of point {name!r}, which no point line defines "
                              f"(points: {names[:10]})", token=name)
        obs_point.append(idx[name])
        obs_img.append(image)
        obs_px.append((u, v))
    if not names:
        raise FormatError(path, None, "no control points defined")
    return ControlPoints(tuple(names), np.asarray(xyz, np.float64).reshape(-1, 3),
                         np.asarray(sigma, np.float64).reshape(-1, 3), np.asarray(check, bool),
                         np.asarray(obs_point, np.int64), tuple(obs_img),
                         np.asarray(obs_px, np.float64).reshape(-1, 2), crs)


def _pixel_shift(pixel_origin: str) -> float:
    if pixel_origin not in ("colmap", "opencv"):
        raise ValueError(f"pixel_origin={pixel_origin!r} must be 'colmap' or 'opencv'.")
    return 0.0 if pixel_origin == "colmap" else 0.5


_GEOGRAPHIC = re.compile(r"(EPSG:4326\b|\+proj=(longlat|latlong)\b)", re.IGNORECASE)


def read_odm_gcp_list(path: str | os.PathLike, *, sigma_m: float = 0.05, sigma_z_m: float | None = None,
                      pixel_origin: str = "opencv") -> ControlPoints:
    """Read an OpenDroneMap gcp_list.txt (module docstring); every GCP gets sigma `sigma_m`
    (and `sigma_z_m` vertically, default the same). Raises FormatError naming line and token."""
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
    key_of, names, xyz = {}, [], []
    obs_point, obs_img, obs_px = [], [], []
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
        image = tok[5]
        name = tok[6] if len(tok) > 6 else None
        key = name if name is not None else (gx, gy, gz)
        if key not in key_of:
            key_of[key] = len(names)
            names.append(name if name is not None else f"gcp{len(names) + 1}")
            xyz.append((gx, gy, gz))
        elif name is not None and not np.allclose(xyz[key_of[key]], (gx, gy, gz), rtol=0, atol=1e-6):
            raise FormatError(path, ln0, f"GCP {name!r} has coordinates {xyz[key_of[key]]} on an earlier "
                              f"line and {(gx, gy, gz)} here")
        obs_point.append(key_of[key])
        obs_img.append(image)
        obs_px.append((u + shift, v + shift))
    if not names:
        raise FormatError(path, None, "no GCP rows after the coordinate-system line")
    xyz = np.asarray(xyz, np.float64)
    enu = None
    if _GEOGRAPHIC.search(crs):
        # ODM rows are lon lat alt for geographic CRSs.
        xyz, enu = _enu_from_lonlat(xyz)
    sz = sigma_m if sigma_z_m is None else sigma_z_m
    sigma = np.tile([sigma_m, sigma_m, sz], (len(names), 1)).astype(np.float64)
    return ControlPoints(tuple(names), xyz, sigma, np.zeros(len(names), bool),
                         np.asarray(obs_point, np.int64), tuple(obs_img),
                         np.asarray(obs_px, np.float64).reshape(-1, 2), crs, enu)


def read_control_file(path: str | os.PathLike, **kwargs) -> ControlPoints:
    """Read either format, told apart by the first data line: a jaxcal point line (name X Y Z
    sigma ...) or ``CRS ...`` -> `read_gcp_file`; anything else (a coordinate-system line) ->
    `read_odm_gcp_list`. Keyword arguments go to the chosen reader."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "GCP file does not exist")
    first = ""
    for raw in path.read_text(encoding="utf-8").splitlines():
        first = raw.split("#", 1)[0].strip()
        if first:
            break
    tok = first.split()
    jaxcal_fmt = bool(tok) and (tok[0].upper() == "CRS" or (len(tok) in (5, 6, 7) and _is_number_row(" ".join(tok[1:4]))))
    return (read_gcp_file if jaxcal_fmt else read_odm_gcp_list)(path, **kwargs)


def _is_number_row(s: str) -> bool:
    tok = s.split()
    try:
        [float(t) for t in tok[:3]]
        return len(tok) >= 3
    except ValueError:
        return False


def _enu_from_lonlat(lonlatalt):
    """WGS84 (lon deg, lat deg, h m) -> local ENU (m) at the first point (tangent plane)."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)

    def ecef(lon, lat, h):
        lon, lat = np.radians(lon), np.radians(lat)
        n = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
        return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                         (n * (1 - e2) + h) * np.sin(lat)], -1)

    lon0, lat0, h0 = lonlatalt[0]
    p = ecef(lonlatalt[:, 0], lonlatalt[:, 1], lonlatalt[:, 2]) - ecef(lon0, lat0, h0)
    lo, la = np.radians(lon0), np.radians(lat0)
    R = np.array([[-np.sin(lo), np.cos(lo), 0],
                  [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
                  [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]])
    return p @ R.T, (float(lat0), float(lon0), float(h0))


# ----------------------------------------------------------------------------- attach


def _match_images(problem, cp: ControlPoints, path_hint: str):
    names = problem.image_names
    if names is None:
        raise ValueError("attach_control: the problem has no image_names to match observations to.")
    full = {n: i for i, n in enumerate(names)}
    base = {}
    for i, n in enumerate(names):
        base.setdefault(os.path.basename(n), i)
    idx = np.full(len(cp.obs_image_name), -1, np.int64)
    for k, n in enumerate(cp.obs_image_name):
        idx[k] = full.get(n, base.get(os.path.basename(n), -1))
    return idx


def _rays_world(problem, image_idx, pixels):
    """Projection centres (k, 3) and unit viewing rays (k, 3) in world coordinates."""
    import jax.numpy as jnp

    from ..camera import cam_from_img, get_model
    from ..geometry import so3

    model = get_model(problem.model)
    params = np.asarray(problem.intrinsics)[np.asarray(problem.image_camera)[image_idx]]
    ray = np.asarray(cam_from_img(model, jnp.asarray(params), jnp.asarray(pixels)))
    if ray.shape[-1] == 2:
        ray = np.concatenate([ray, np.ones(ray.shape[:-1] + (1,))], -1)
    R = np.asarray(so3.matrix_from_quat(np.asarray(problem.quat_wxyz)[image_idx]))
    t = np.asarray(problem.translation)[image_idx]
    centre = -np.einsum("kji,kj->ki", R, t)
    d = np.einsum("kji,kj->ki", R, ray)
    return centre, d / np.linalg.norm(d, axis=-1, keepdims=True)


def transform_problem(problem, s, R, t):
    """The problem in the frame X' = s R X + t (poses: R_i' = R_i R^T, t_i' = s t_i - R_i' t)."""
    from ..geometry import so3

    Ri = np.asarray(so3.matrix_from_quat(problem.quat_wxyz))
    Rn = Ri @ R.T
    tn = s * np.asarray(problem.translation) - np.einsum("kij,j->ki", Rn, t)
    qn = np.asarray(so3.quat_from_matrix(Rn))
    pts = s * np.asarray(problem.points) @ R.T + t
    return problem.replace(quat_wxyz=qn, translation=tn, points=pts)


def attach_control(problem, control: ControlPoints, *, georeference: bool = True, origin=None):
    """Add GCPs (tie points with a position prior) and check points to `problem`.

    Each GCP observed in at least two of the problem's images is triangulated from the current
    poses and intrinsics and appended as a new point with its observations. With `georeference`
    (needs >= 3 such GCPs) the whole problem is first moved by the similarity (Umeyama) that takes
    the triangulated GCPs onto their surveyed coordinates, so that a controlled solve starts near
    the datum. Coordinates are made local: `origin` (default: the GCP centroid rounded to 1 m, or
    the problem's existing origin) is subtracted and kept in `BundleProblem.origin`.

    Check points go to check_xyz / check_obs_* (never into the adjustment).
    Returns the new BundleProblem; meta["control"] lists the observations that were skipped.
    """
    img_idx = _match_images(problem, control, "")
    found = img_idx >= 0
    skipped = [control.obs_image_name[k] for k in np.flatnonzero(~found)]
    if origin is None:
        origin = problem.origin if problem.origin is not None else np.round(control.xyz.mean(0))
    origin = np.asarray(origin, np.float64)
    xyz_local = control.xyz - origin

    gcp_ids = [g for g in range(len(control.names)) if not control.is_check[g]]
    tri, used = {}, []
    for g in gcp_ids:
        ks = np.flatnonzero((control.obs_point == g) & found)
        if len(np.unique(img_idx[ks])) >= 2:
            c, d = _rays_world(problem, img_idx[ks], control.obs_pixels[ks])
            tri[g] = np.asarray(triangulate_rays(c, d, np.zeros(len(c), np.int64), 1))[0]
            used.append(g)
    if not used:
        raise ValueError(f"attach_control: no GCP is observed in two or more of the problem's images "
                         f"(unmatched image names: {sorted(set(skipped))[:5]}); nothing to attach.")
    if not georeference and problem.origin is not None and np.any(problem.origin != origin):
        shift = np.asarray(problem.origin, np.float64) - origin  # same frame, new local origin
        problem = transform_problem(problem, 1.0, np.eye(3), shift)
        tri = {g: x + shift for g, x in tri.items()}
    if georeference:
        if len(used) < 3:
            raise ValueError(f"attach_control(georeference=True) needs >= 3 GCPs seen in two images, "
                             f"got {len(used)} ({[control.names[g] for g in used]}).")
        s, R, t = umeyama(np.array([tri[g] for g in used]), xyz_local[used])
        problem = transform_problem(problem, s, R, t)
        tri = {g: s * R @ x + t for g, x in tri.items()}

    n_pt = problem.num_points
    new_pts = [tri[g] for g in used]
    obs_px, obs_img, obs_pt = [problem.obs_pixels], [problem.obs_image], [problem.obs_point]
    for j, g in enumerate(used):
        ks = np.flatnonzero((control.obs_point == g) & found)
        obs_px.append(control.obs_pixels[ks])
        obs_img.append(img_idx[ks])
        obs_pt.append(np.full(len(ks), n_pt + j, np.int64))
    changes = dict(
        points=np.concatenate([problem.points, np.reshape(new_pts, (-1, 3))]),
        obs_pixels=np.concatenate(obs_px), obs_image=np.concatenate(obs_img).astype(np.int64),
        obs_point=np.concatenate(obs_pt).astype(np.int64),
        gcp_point=np.arange(n_pt, n_pt + len(used), dtype=np.int64),
        gcp_xyz=xyz_local[used], gcp_sigma=control.sigma[used],
        gcp_names=tuple(control.names[g] for g in used), origin=origin,
    )
    if problem.obs_sigma_px is not None:
        extra = sum(len(a) for a in obs_px[1:])
        changes["obs_sigma_px"] = np.concatenate([problem.obs_sigma_px, np.ones(extra)])
    chk = [g for g in range(len(control.names)) if control.is_check[g]]
    if chk:
        ks = np.flatnonzero(np.isin(control.obs_point, chk) & found)
        remap = {g: j for j, g in enumerate(chk)}
        changes.update(
            check_xyz=xyz_local[chk], check_names=tuple(control.names[g] for g in chk),
            check_obs_pixels=control.obs_pixels[ks], check_obs_image=img_idx[ks],
            check_obs_point=np.array([remap[int(g)] for g in control.obs_point[ks]], np.int64))
    meta = dict(problem.meta)
    meta["control"] = {"crs": control.crs, "skipped_observations": skipped,
                       "unused_gcps": [control.names[g] for g in gcp_ids if g not in used],
                       "enu_origin_llh": control.enu_origin_llh}
    changes["meta"] = meta
    return problem.replace(**changes)


def attach_position_priors(problem, lat_deg, lon_deg, alt_m, *, sigma_xy_m: float = 5.0,
                           sigma_z_m: float = 10.0):
    """Camera-position priors from GNSS (e.g. EXIF GPS), one (lat, lon, alt) per image (NaN = none).

    The positions become a local east-north-up frame in metres (WGS84 tangent plane at the first
    image with GNSS); the problem is first moved onto it by the similarity (Umeyama) from its
    projection centres to the GNSS positions (>= 3 non-collinear needed), so that a
    Gauge.controlled() solve starts near the datum. Sets position_prior_xyz / _sigma (inf where
    an image has no GNSS) and meta["control"]["enu_origin_llh"]. Returns the new BundleProblem.
    """
    from ..geometry import so3

    lla = np.stack([np.asarray(lon_deg, float), np.asarray(lat_deg, float), np.asarray(alt_m, float)], -1)
    if lla.shape != (problem.num_images, 3):
        raise ValueError(f"attach_position_priors: expected {problem.num_images} positions (one per "
                         f"image), got {lla.shape[0]}.")
    ok = np.all(np.isfinite(lla), 1)
    if ok.sum() < 3:
        raise ValueError(f"attach_position_priors: {ok.sum()} images have GNSS positions; >= 3 are "
                         f"needed to define the datum.")
    enu = np.full((problem.num_images, 3), np.nan)
    first = int(np.flatnonzero(ok)[0])
    enu_ok, origin_llh = _enu_from_lonlat(np.concatenate([lla[first:first + 1], lla[ok]]))
    enu[ok] = enu_ok[1:]
    R = np.asarray(so3.matrix_from_quat(problem.quat_wxyz))
    centres = -np.einsum("kji,kj->ki", R, np.asarray(problem.translation))
    spread = np.linalg.svd(enu[ok] - enu[ok].mean(0), compute_uv=False)
    if spread[1] < 1e-3 * max(spread[0], 1e-12):
        raise ValueError("attach_position_priors: the GNSS positions are collinear; they cannot fix "
                         "the rotation about that line. Add GCPs.")
    s, Rs, t = umeyama(centres[ok], enu[ok])
    moved = transform_problem(problem, s, Rs, t)
    sigma = np.where(ok[:, None], np.array([sigma_xy_m, sigma_xy_m, sigma_z_m]), np.inf)
    meta = dict(moved.meta)
    meta["control"] = {**meta.get("control", {}), "enu_origin_llh": origin_llh,
                       "position_priors": int(ok.sum())}
    return moved.replace(position_prior_xyz=np.where(ok[:, None], enu, 0.0), position_prior_sigma=sigma,
                         meta=meta)
