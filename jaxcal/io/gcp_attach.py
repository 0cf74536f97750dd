"""Attaching control to a BundleProblem: GCPs become tie points with a position prior (the
problem moved onto their datum first), check points are kept apart for the check after the
solve, and GNSS camera positions become position priors. Conventions in `jaxcal.io.gcp`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..geometry.similarity import umeyama
from ..geometry.triangulate import triangulate_rays
from .crs import LocalFrame, _horizontal, _linear_unit
from .gcp_parse import _lookup, _opensfm_pixels

if TYPE_CHECKING:
    from .gcp import ControlPoints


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


def _match_images(problem, cp: ControlPoints, path_hint: str = ""):
    """Problem image index of each observation (-1 when no image matches): full name, else file
    name, else file name without extension (Metashape labels)."""
    names = problem.image_names
    if names is None:
        raise ValueError("attach_control: the problem has no image_names to match observations to.")
    table = {n: i for i, n in enumerate(names)}
    idx = np.full(len(cp.obs_image_name), -1, np.int64)
    for k, n in enumerate(cp.obs_image_name):
        i = _lookup(table, n)
        idx[k] = -1 if i is None else i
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


def control_pixels(problem, control: ControlPoints, img_idx):
    """Observation pixels in the problem's pixel origin (normalized ones via camera sizes)."""
    px = np.array(control.obs_pixels, np.float64)
    if control.pixels_normalized:
        if problem.camera_sizes is None:
            raise ValueError("attach_control: the control points have OpenSfM normalized coordinates "
                             "and the problem has no camera_sizes; read them with "
                             "read_opensfm_gcp(..., image_sizes={name: (w, h)}).")
        sizes = np.asarray(problem.camera_sizes, np.float64)[np.asarray(problem.image_camera)]
        for k in np.flatnonzero(img_idx >= 0):
            px[k] = _opensfm_pixels(px[k], *sizes[img_idx[k]])
    if problem.meta.get("pixel_origin", "colmap") == "opencv":
        px = px - 0.5
    return px


def _local_coordinates(control: ControlPoints, frame: LocalFrame):
    """control.xyz in `frame`'s local metres (from control's own CRS when it names one)."""
    crs = control.crs_obj
    if crs is None or crs == frame.crs:
        return frame.to_local(control.xyz)
    return LocalFrame(crs, frame.work_crs, frame.origin).to_local(control.xyz)


def attach_control(problem, control: ControlPoints, *, georeference: bool = True, origin=None,
                   frame: LocalFrame | None = None):
    """Add GCPs (tie points with a position prior) and check points to `problem`.

    Each GCP observed in at least two of the problem's images is triangulated from the current
    poses and intrinsics and appended as a new point with its observations. With `georeference`
    (needs >= 3 such GCPs) the whole problem is first moved by the similarity (Umeyama) that takes
    the triangulated GCPs onto their surveyed coordinates, so that a controlled solve starts near
    the datum (fitted on the 3-D GCPs when >= 3 are used; 2-D GCPs' heights are placeholders and
    their gcp_sigma is inf vertically).

    Coordinates become local metres. With `frame` (a `jaxcal.io.crs.LocalFrame`), or when the
    control CRS is geographic or not in metres (then `control.local_frame()`), they are converted
    to the frame and the problem's origin is the frame's. Otherwise (projected metres, or no CRS)
    `origin` (default: the problem's existing origin, else the GCP centroid rounded to 1 m) is
    subtracted. `BundleProblem.origin` keeps it; meta["control"]["frame"] describes the frame
    (`LocalFrame.describe`) when the CRS is known. OpenSfM normalized observations are converted
    with the problem's camera sizes.

    Check points go to check_xyz / check_obs_* (never into the adjustment).
    Returns the new BundleProblem; meta["control"] lists the observations that were skipped.
    """
    img_idx = _match_images(problem, control)
    found = img_idx >= 0
    skipped = [control.obs_image_name[k] for k in np.flatnonzero(~found)]
    obs_pixels = control_pixels(problem, control, img_idx)
    crs = control.crs_obj
    if frame is None and crs is not None:
        h = _horizontal(crs)
        if h.is_geographic or abs(_linear_unit(h) - 1.0) > 1e-12:
            frame = control.local_frame()
    if frame is not None:
        if origin is not None and np.any(np.asarray(origin, np.float64) != frame.origin):
            raise ValueError(f"attach_control: give either origin= or frame= (frame.origin is "
                             f"{frame.origin.tolist()}, origin {list(origin)}).")
        origin = frame.origin
        xyz_local = _local_coordinates(control, frame)
    else:
        if origin is None:
            origin = problem.origin if problem.origin is not None else np.round(control.xyz.mean(0))
        origin = np.asarray(origin, np.float64)
        xyz_local = control.xyz - origin
        if crs is not None:
            try:
                frame = LocalFrame(crs, crs, origin)
            except ValueError:  # e.g. a geocentric CRS: shifted only, no map frame to describe
                frame = None
    origin = np.asarray(origin, np.float64)

    gcp_ids = [g for g in range(len(control.names)) if not control.is_check[g]]
    tri, used = {}, []
    for g in gcp_ids:
        ks = np.flatnonzero((control.obs_point == g) & found)
        if len(np.unique(img_idx[ks])) >= 2:
            c, d = _rays_world(problem, img_idx[ks], obs_pixels[ks])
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
        # a 2-D GCP's height is a placeholder: fit on the 3-D GCPs when they can fix a datum
        fit = [g for g in used if not control.is_2d[g]]
        fit = fit if len(fit) >= 3 else used
        s, R, t = umeyama(np.array([tri[g] for g in fit]), xyz_local[fit])
        problem = transform_problem(problem, s, R, t)
        tri = {g: s * R @ x + t for g, x in tri.items()}

    n_pt = problem.num_points
    new_pts = [tri[g] for g in used]
    obs_px, obs_img, obs_pt = [problem.obs_pixels], [problem.obs_image], [problem.obs_point]
    for j, g in enumerate(used):
        ks = np.flatnonzero((control.obs_point == g) & found)
        obs_px.append(obs_pixels[ks])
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
            check_obs_pixels=obs_pixels[ks], check_obs_image=img_idx[ks],
            check_obs_point=np.array([remap[int(g)] for g in control.obs_point[ks]], np.int64))
    meta = dict(problem.meta)
    meta["control"] = {"crs": control.crs, "skipped_observations": skipped,
                       "unused_gcps": [control.names[g] for g in gcp_ids if g not in used],
                       "warnings": list(control.warnings), "source": control.source,
                       "frame": None if frame is None else frame.describe()}
    changes["meta"] = meta
    return problem.replace(**changes)


def attach_position_priors(problem, lat_deg, lon_deg, alt_m, *, sigma_xy_m: float = 5.0,
                           sigma_z_m: float = 10.0, frame: LocalFrame | None = None):
    """Camera-position priors from GNSS (e.g. EXIF GPS), one (lat, lon, alt) per image (NaN = none).

    Without `frame` the positions become a local east-north-up frame in metres (WGS84 tangent
    plane at the first image with GNSS; meta["control"]["enu_origin_llh"]). With a
    `jaxcal.io.crs.LocalFrame` (e.g. the GCPs' `control.local_frame()`, so that GCPs and GNSS
    share one frame) they become `frame.from_wgs84(...)` and the problem's origin is the frame's
    (meta["control"]["frame"]; enu_origin_llh None). Heights pass through: ellipsoidal or
    above-sea-level EXIF altitude is not reduced to the GCPs' height system
    (`jaxcal.io.crs.HEIGHT_NOTE`). The problem is first moved onto the positions by the
    similarity (Umeyama) from its projection centres (>= 3 non-collinear needed), so that a
    Gauge.controlled() solve starts near the datum. Sets position_prior_xyz / _sigma (inf where
    an image has no GNSS). Returns the new BundleProblem.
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
    if frame is None:
        first = int(np.flatnonzero(ok)[0])
        enu_ok, origin_llh = _enu_from_lonlat(np.concatenate([lla[first:first + 1], lla[ok]]))
        enu[ok] = enu_ok[1:]
        info = {"enu_origin_llh": origin_llh}
    else:
        enu[ok] = frame.from_wgs84(lla[ok, 1], lla[ok, 0], lla[ok, 2])
        info = {"enu_origin_llh": None, "frame": frame.describe()}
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
    meta["control"] = {**meta.get("control", {}), **info, "position_priors": int(ok.sum())}
    changes = {} if frame is None else {"origin": frame.origin}
    return moved.replace(position_prior_xyz=np.where(ok[:, None], enu, 0.0), position_prior_sigma=sigma,
                         meta=meta, **changes)
