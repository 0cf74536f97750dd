"""Checking ground control against a block before it is trusted (real GCP files are messy).

`diagnose_control(problem, control)` matches each GCP observation to the block's images
(observations of absent or unregistered images are counted, skipped and listed), then tests the
pixel coordinates: every GCP seen in >= 2 images is triangulated from the block's current poses
and intrinsics (jaxcal.geometry.triangulate) under each candidate pixel convention (as given;
scaled by 2 or 1/2, i.e. measured on half- or double-resolution copies; rotated by the EXIF
orientation 90 deg either way), and the one whose rays meet best (lowest median RMS
reprojection error over the GCPs) is chosen. A non-identity convention is applied only when it
is at least `min_gain` times better than the pixels as given, and said so. GCPs whose rays still
do not meet (RMS above `reject_px` and `reject_factor` x the median) are rejected, with the
figure. With >= 3 GCPs the triangulated points are compared with the surveyed ones after a
similarity (Umeyama; `similarity_fit`, which uses only X Y of 2-D points): a GCP far off that
fit (a wrong coordinate, a mislabelled target) is flagged. Whole-file mistakes get one line
each: a single GCP (no datum), every observation in one image (nothing can be triangulated),
heights in feet in a metre CRS (the surveyed height spread is 3.28x the block's once the scale
comes from X Y alone; >= 4 3-D GCPs with relief). All findings come back as `ControlDiagnosis`
(JSON-able, with one-line warnings).

Before the diagnosis, `detect_2d_control` takes control whose heights are all equal (all 0 in
many ODM files) as 2-D control, and `check_roles` checks the names a caller makes check points.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..geometry.similarity import umeyama
from ..io.crs import _horizontal, _linear_unit, parse_crs
from ..io.gcp import ZERO_HEIGHTS_WARNING

#: feet per metre (international foot 0.3048 m; the US survey foot differs by 2 ppm)
FEET_PER_M = 1.0 / 0.3048

# candidate pixel conventions: (name, scale, rotation); rotation "cw" means the pixels were
# measured on an image displayed rotated 90 deg clockwise (EXIF orientation 6), "ccw" EXIF 8
CANDIDATES = (("as given", 1.0, None), ("scaled x2", 2.0, None), ("scaled x0.5", 0.5, None),
              ("rotated cw", 1.0, "cw"), ("rotated ccw", 1.0, "ccw"),
              ("scaled x2, rotated cw", 2.0, "cw"), ("scaled x2, rotated ccw", 2.0, "ccw"))


@dataclasses.dataclass
class ControlDiagnosis:
    """What was found in a control file against one block, and what was done about it.

    pixel_convention: the chosen candidate's name; candidates: {name: median RMS px};
    per_point: one dict per control point (name, role, is_2d, observations, used_observations,
    absent_images, ray_rms_px, helmert_residual_m (X Y distance only for a 2-D point), status);
    skipped: [(point, image, line)] of
    observations naming absent images; warnings: one-line strings.
    """

    pixel_convention: str
    candidates: dict
    per_point: list
    skipped: list
    warnings: list
    usable: list  # names of GCPs that may enter the adjustment (>= 2 images, not rejected)

    def to_json(self) -> dict:
        from .._json import to_json

        return to_json(dataclasses.asdict(self))


def match_images(image_names, obs_image_name) -> np.ndarray:
    """Index of each observation's image in `image_names` (full name, else base name); -1 when
    absent."""
    full = {n: i for i, n in enumerate(image_names)}
    base = {}
    for i, n in enumerate(image_names):
        base.setdefault(os.path.basename(n), i)
    return np.array([full.get(n, base.get(os.path.basename(n), -1)) for n in obs_image_name],
                    np.int64)


def transform_pixels(pixels, scale: float, rotation, width, height) -> np.ndarray:
    """Pixels measured under a candidate convention -> the block's (continuous, COLMAP origin)
    pixels. width, height (k,) of each observation's image in the block."""
    uv = np.asarray(pixels, np.float64) * scale
    if rotation == "cw":  # displayed = raw rotated 90 deg cw: raw (u, v) = (v', H - u')
        uv = np.stack([uv[:, 1], height - uv[:, 0]], -1)
    elif rotation == "ccw":  # raw (u, v) = (W - v', u')
        uv = np.stack([width - uv[:, 1], uv[:, 0]], -1)
    return uv


def triangulate_control(problem, img_idx, pixels, point_idx, num_points):
    """(points (n, 3), rms_px (n,), num_views (n,)) of control points from the block's cameras."""
    import jax.numpy as jnp

    from ..geometry.triangulate import triangulate

    if not len(img_idx):
        return np.zeros((num_points, 3)), np.full(num_points, np.inf), np.zeros(num_points, int)
    params = jnp.asarray(np.asarray(problem.intrinsics, np.float64)[np.asarray(problem.image_camera)[img_idx]])
    q = np.asarray(problem.quat_wxyz, np.float64)[img_idx]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    out = triangulate(problem.model, params, jnp.asarray(q),
                      jnp.asarray(np.asarray(problem.translation, np.float64)[img_idx]),
                      jnp.asarray(pixels, jnp.float64), jnp.asarray(point_idx), int(num_points))
    X = np.asarray(out["points"])
    n = np.asarray(out["num_views"])
    rms = np.where(n >= 2, np.asarray(out["rms_px"]), np.inf)
    # a point behind any of its cameras is no intersection
    R = np.asarray(jnp.asarray(q))
    from ..geometry import so3_np

    Rm = so3_np.matrix_from_quat(R)
    depth = np.einsum("kij,kj->ki", Rm, X[point_idx])[:, 2] + np.asarray(problem.translation)[img_idx][:, 2]
    behind = np.zeros(num_points, bool)
    np.logical_or.at(behind, point_idx, depth <= 0)
    rms = np.where(behind | ~np.isfinite(rms), np.inf, rms)
    return X, rms, n


def diagnose_control(problem, control, *, min_gain: float = 5.0, reject_px: float = 20.0,
                     reject_factor: float = 5.0, helmert_factor: float = 5.0):
    """Check `control` (jaxcal.io.gcp.ControlPoints, coordinates in the block's local frame)
    against `problem` (module docstring). 2-D points (`control.is_2d`) enter the similarity fit
    with X Y only, and their helmert_residual_m is an X Y distance. Returns (control with the
    chosen pixel convention applied, ControlDiagnosis)."""
    names = list(control.names)
    lines = getattr(control, "obs_line", None)
    img_idx = match_images(problem.image_names or (), control.obs_image_name)
    found = img_idx >= 0
    skipped = [(names[int(control.obs_point[k])], control.obs_image_name[k],
                int(lines[k]) if lines is not None else None) for k in np.flatnonzero(~found)]
    warnings = list(getattr(control, "warnings", ()) or ())
    if skipped:
        imgs = sorted({s[1] for s in skipped})
        warnings.append(f"{len(skipped)} control observations name images that are not in the block "
                        f"({len(imgs)} images: {', '.join(imgs[:8])}{' ...' if len(imgs) > 8 else ''}); "
                        f"skipped")
    k_ok = np.flatnonzero(found)
    sizes = np.asarray(problem.camera_sizes, np.float64)[np.asarray(problem.image_camera)[img_idx[k_ok]]] \
        if problem.camera_sizes is not None else None
    n = len(names)
    gcp = ~np.asarray(control.is_check, bool)
    flat = _is_2d(control)
    views = np.bincount(control.obs_point[k_ok], minlength=n)
    img_views = np.array([len(set(img_idx[k_ok][control.obs_point[k_ok] == g])) for g in range(n)])

    chosen, cands = _pixel_convention(problem, control, img_idx[k_ok], k_ok, sizes, img_views,
                                      min_gain, warnings)
    px_all = control.obs_pixels.copy()
    if chosen[0] != "as given":
        px_all[k_ok] = transform_pixels(control.obs_pixels[k_ok], chosen[1], chosen[2],
                                        sizes[:, 0], sizes[:, 1])
    fixed = dataclasses.replace(control, obs_pixels=px_all)
    X, rms, _ = triangulate_control(problem, img_idx[k_ok], px_all[k_ok], control.obs_point[k_ok], n)

    status, med = _point_status(views, img_views, rms, reject_px, reject_factor)
    ok = np.array([s == "ok" for s in status])
    helmert = _helmert_check(X, control, ok & gcp, ok, flat, helmert_factor, warnings)
    one_image = len(k_ok) > 0 and len(np.unique(img_idx[k_ok])) == 1
    if one_image:
        warnings.append(f"all {len(k_ok)} control observations are in one image "
                        f"({control.obs_image_name[k_ok[0]]}): the points cannot be triangulated (each "
                        f"needs >= 2 images), so none is usable; measure them in at least one more image")
    for g in range(n):
        if one_image and status[g].startswith("seen in 1 image"):
            continue  # said once above for the whole file
        if status[g].startswith("rejected") or (status[g] != "ok" and views[g]):
            warnings.append(f"control point {names[g]}: {status[g]}; not used")
    if int(gcp.sum()) == 1:
        g = int(np.flatnonzero(gcp)[0])
        warnings.append(f"the control file has one GCP only ({names[g]}): a datum needs >= 3 GCPs (3-D) "
                        f"or camera positions; without camera positions the block is adjusted as a free "
                        f"network and {names[g]} is only a tie point")
    if np.isfinite(med) and med > 5.0:
        warnings.append(f"GCP rays meet only to {med:.1f} px (median RMS over GCPs): the GCP image "
                        f"measurements are rough; their observations are weighted by that figure")
    per_point = []
    for g in range(n):
        absent = sorted({control.obs_image_name[k] for k in np.flatnonzero(~found)
                         if control.obs_point[k] == g})
        per_point.append(dict(name=names[g], role="check" if not gcp[g] else "gcp",
                              is_2d=bool(flat[g]), observations=int(np.sum(control.obs_point == g)),
                              used_observations=int(views[g]), images=int(img_views[g]),
                              absent_images=absent, ray_rms_px=float(rms[g]),
                              helmert_residual_m=float(helmert[g]), status=status[g]))
    diag = ControlDiagnosis(pixel_convention=chosen[0], candidates=cands, per_point=per_point,
                            skipped=skipped, warnings=warnings,
                            usable=[names[g] for g in np.flatnonzero(ok)])
    return fixed, diag


def _pixel_convention(problem, control, img_idx, k_ok, sizes, img_views, min_gain: float,
                      warnings: list[str]):
    """The pixel convention (`CANDIDATES`) under which the control rays meet best.

    Each candidate is scored by the median ray RMS (px) of the points seen in >= 2 images; one
    other than "as given" is chosen only when it beats "as given" by `min_gain` times. `img_idx`
    and `sizes` (width, height px) are those of the matched observations `k_ok`. Appends the
    finding to `warnings`; returns ((name, scale, rotation), {name: score px or None when the
    pixels would fall outside the images}).
    """
    n = len(control.names)
    cands = {}
    best = ("as given", 1.0, None)
    best_score = np.inf
    score_given = np.inf
    for cname, scale, rot in CANDIDATES:
        if (scale != 1.0 or rot) and sizes is None:
            continue
        W = sizes[:, 0] if sizes is not None else None
        H = sizes[:, 1] if sizes is not None else None
        px = transform_pixels(control.obs_pixels[k_ok], scale, rot, W, H)
        if sizes is not None and np.any((px < 0) | (px > sizes)):
            cands[cname] = None  # pixels would fall outside the images
            continue
        _, rms, _ = triangulate_control(problem, img_idx, px, control.obs_point[k_ok], n)
        r = rms[(img_views >= 2)]
        score = float(np.median(r)) if r.size else np.inf
        cands[cname] = score
        if cname == "as given":
            score_given = score
        if score < best_score:
            best, best_score = (cname, scale, rot), score
    chosen = ("as given", 1.0, None)
    if best[0] != "as given" and best_score * min_gain <= score_given:
        chosen = best
        warnings.append(f"GCP pixel coordinates: rays meet to {_fmt(score_given)} px (median RMS) as "
                        f"given but to {_fmt(best_score)} px {best[0]}: the GCPs were probably "
                        f"measured on {_what(best)}; applied '{best[0]}'")
    elif best[0] != "as given" and best_score < score_given:
        warnings.append(f"GCP pixel coordinates: '{best[0]}' fits slightly better ({_fmt(best_score)} "
                        f"vs {_fmt(score_given)} px median RMS) but not by {min_gain:g}x; kept as given")
    return chosen, cands


def _point_status(views, img_views, rms, reject_px: float, reject_factor: float):
    """(status per point: "ok" or why it is not used, median ray RMS px of the triangulable
    points). A point is rejected when its rays meet worse than `reject_px` px and than
    `reject_factor` times the median."""
    status = []
    finite = rms[(img_views >= 2) & np.isfinite(rms)]
    med = float(np.median(finite)) if finite.size else np.inf
    for g in range(len(views)):
        if views[g] == 0:
            status.append("not observed in the block's images")
        elif img_views[g] < 2:
            status.append("seen in 1 image only: cannot be triangulated")
        elif not np.isfinite(rms[g]):
            status.append("rays do not intersect in front of the cameras")
        elif rms[g] > reject_px and rms[g] > reject_factor * med:
            status.append(f"rejected: rays meet to {rms[g]:.1f} px RMS (> {reject_px:g} px and > "
                          f"{reject_factor:g}x the median {med:.1f} px)")
        else:
            status.append("ok")
    return status, med


def _helmert_check(X, control, use_mask, ok, flat, helmert_factor: float, warnings: list[str]):
    """Distance (m; X Y only for 2-D points, NaN where not computed) of each usable point's
    triangulation `X` (block frame) from its surveyed coordinates after the similarity fitted on
    the usable GCPs `use_mask` (needs >= 3). Appends to `warnings` a poor overall fit, height
    unit mix-ups and single points far off the fit."""
    names = list(control.names)
    helmert = np.full(len(names), np.nan)
    use = np.flatnonzero(use_mask)
    surveyed = np.asarray(control.xyz, np.float64)
    sigma = np.asarray(control.sigma, np.float64)
    if len(use) < 3:
        return helmert
    s, R, t = similarity_fit(X[use], surveyed[use], flat[use])
    d = s * X[ok] @ R.T + t - surveyed[ok]
    d[flat[ok], 2] = 0.0
    helmert[ok] = np.linalg.norm(d, axis=1)
    med_h = float(np.median(helmert[use]))
    sig_use = sigma[use]
    sig_med = float(np.median(sig_use[np.isfinite(sig_use)]))
    use3 = use[~flat[use]]
    if len(use3) >= 3:
        warnings += _feet_heights(X[use3], surveyed[use3], [names[g] for g in use3],
                                  getattr(control, "crs", None))
    if med_h > 10 * sig_med:
        warnings.append(f"the GCPs' rays fit their surveyed coordinates by a similarity only to "
                        f"{med_h:.2f} m (median over {len(use)} GCPs) while their sigma is "
                        f"{sig_med:.3g} m: the coordinates or the image measurements are unreliable "
                        f"at that level, and the adjustment bends the block to fit them; trust "
                        f"the check-point figures, not the GCP residuals")
    for g in np.flatnonzero(ok):
        sig_g = sigma[g][np.isfinite(sigma[g])]
        if len(use) >= 4 and helmert[g] > helmert_factor * max(med_h, 3 * float(np.max(sig_g))):
            warnings.append(f"control point {names[g]}: {helmert[g]:.2f} m from the similarity fit of "
                            f"the other GCPs' rays (median {med_h:.2f} m): a wrong coordinate or a "
                            f"mislabelled target? kept; check it")
    return helmert


def _is_2d(control) -> np.ndarray:
    """control.is_2d as a bool array (all False for objects without it)."""
    f = getattr(control, "is_2d", None)
    return np.zeros(len(control.names), bool) if f is None else np.asarray(f, bool).reshape(-1)


def similarity_fit(src, dst, is_2d=None, *, iterations: int = 200):
    """The similarity dst ~ s R src + t fitted on all three axes of 3-D points and on X Y only
    of 2-D points (`is_2d`, whose dst heights are placeholders).

    Without 2-D points this is `umeyama`. Otherwise the 2-D points' target heights start at the
    3-D points' median height (at their own heights when all are 2-D; equal in a 2-D file, so a
    levelled start) and are replaced by the fit's own heights until they move less than 1e-9 of
    the horizontal extent; each such step lowers the misfit (X Y of the 2-D points, all axes of
    the others), so it converges, linearly, to that least-squares fit.

    Args:
        src, dst: (n, 3) corresponding points, n >= 3.
        is_2d: (n,) bool or None.
    Returns:
        (s, R, t) as `umeyama`.
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    flat = np.zeros(len(src), bool) if is_2d is None else np.asarray(is_2d, bool)
    target = dst.copy()
    if flat.any() and not flat.all():
        target[flat, 2] = np.median(dst[~flat, 2])
    s, R, t = umeyama(src, target)
    if not flat.any():
        return s, R, t
    tol = 1e-9 * max(1.0, float(np.ptp(dst[:, :2], axis=0).max()))
    for _ in range(iterations):
        z = (s * src[flat] @ R.T + t)[:, 2]
        if np.max(np.abs(z - target[flat, 2])) <= tol:
            break
        target[flat, 2] = z
        s, R, t = umeyama(src, target)
    return s, R, t


def _metre_crs(crs_text) -> bool:
    """Whether `crs_text` is projected in metres (and, when compound, its heights in metres)."""
    if crs_text is None:
        return False
    try:
        crs = parse_crs(crs_text)
    except ValueError:
        return False
    h = _horizontal(crs)
    if not h.is_projected or abs(_linear_unit(h) - 1.0) > 1e-12:
        return False
    for sub in (crs.sub_crs_list if crs.is_compound else ()):
        if sub.is_vertical and abs(sub.axis_info[0].unit_conversion_factor - 1.0) > 1e-12:
            return False
    return True


def _off_plane(xy, z) -> np.ndarray:
    """z minus its least-squares plane over xy (n, 2)."""
    A = np.c_[xy, np.ones(len(xy))]
    return z - A @ np.linalg.lstsq(A, z, rcond=None)[0]


def _feet_heights(X, surveyed, names, crs_text, *, tol: float = 0.05, min_std_m: float = 1.0) -> list:
    """[warning] when the surveyed heights look like feet in a metre CRS, else [].

    A 3-D similarity with foot heights takes a scale between the horizontal 1 and the vertical
    3.28, so the scale comes from an X Y-only fit (`similarity_fit` with every point 2-D) and the
    block's heights in that fit are compared with the surveyed ones. That fit's tilt is poorly
    determined (X Y see it only through the relief) and a tilt adds a plane to the heights, so
    both spreads are taken about their best-fit planes over the surveyed X Y; a pure slope is
    therefore no evidence, and >= 4 points are needed. Flagged: a spread ratio within `tol` of
    FEET_PER_M, heights that follow the block's (correlation >= 0.9, so scatter is not taken for a
    unit) and a surveyed spread above `min_std_m` (a flat block has none to compare)."""
    if len(X) < 4 or not _metre_crs(crs_text):
        return []
    dz_surveyed = _off_plane(surveyed[:, :2], surveyed[:, 2])
    if float(np.std(dz_surveyed)) <= min_std_m:
        return []
    s, R, t = similarity_fit(X, surveyed, np.ones(len(X), bool))
    dz_block = _off_plane(surveyed[:, :2], (s * X @ R.T + t)[:, 2])
    if float(np.std(dz_block)) <= 0.0:
        return []
    ratio = float(np.std(dz_surveyed) / np.std(dz_block))
    corr = float(np.corrcoef(dz_surveyed, dz_block)[0, 1])
    if abs(ratio / FEET_PER_M - 1.0) > tol or not corr >= 0.9:
        return []
    shown = ", ".join(names[:10]) + (" ..." if len(names) > 10 else "")
    return [f"control heights look like feet in a metre CRS (height spread {ratio:.2f}x the block's, "
            f"{len(names)} GCPs: {shown}): convert them to metres (x 0.3048) or give the CRS that "
            f"the heights are in"]


def detect_2d_control(control, *, tol_m: float = 1e-6):
    """Take control with all-equal heights as 2-D control (heights not surveyed).

    When >= 2 non-check points are not yet 2-D and their heights are all equal (np.ptp <= `tol_m`,
    e.g. all exactly 0, a common placeholder in ODM files), every point becomes 2-D, check
    points too (their heights are equally unsurveyed): `is_2d` all True, so their vertical sigma
    is inf. Points marked 2-D by the file stay so either way. read_odm_gcp_list's all-zero
    warning is dropped from `control.warnings` when this replaces it.

    Args:
        control: jaxcal.io.gcp.ControlPoints.
        tol_m: the largest height range (in the control's units) that counts as equal.
    Returns:
        (control, warnings): the updated control (unchanged when the heights differ) and [] or
        one line for the caller to report (it is not added to control.warnings).
    """
    flat = _is_2d(control)
    cand = np.flatnonzero(~np.asarray(control.is_check, bool) & ~flat)
    z = np.asarray(control.xyz, np.float64)[cand, 2]
    if len(cand) < 2 or float(np.ptp(z)) > tol_m:
        return control, []
    n = len(control.names)
    kept = tuple(w for w in control.warnings if ZERO_HEIGHTS_WARNING not in w)
    out = dataclasses.replace(control, is_2d=np.ones(n, bool), warnings=kept)
    return out, [f"control heights are all {float(z[0]):.3f} m ({n} points): taken as 2-D control "
                 f"(heights not surveyed); their vertical sigma is infinite and no Z check figure "
                 f"is computed"]


def check_roles(control, check_names) -> list:
    """Check the names a caller makes check points (``--check``) against `control`'s roles.

    A 2-D point may be a check point, but only its X Y are checked: it is allowed, with a warning.

    Args:
        control: jaxcal.io.gcp.ControlPoints.
        check_names: names to be check points.
    Returns:
        One warning line per 2-D check point (its Z is not checked).
    Raises:
        ValueError: a name that is no point of `control`, with the points it has.
    """
    names = list(control.names)
    src = getattr(control, "source", "") or "the control points"
    want = list(dict.fromkeys(check_names))
    unknown = [c for c in want if c not in names]
    if unknown:
        raise ValueError(f"--check {','.join(unknown)}: no such point in {src} (points: "
                         f"{', '.join(names[:20])}{' ...' if len(names) > 20 else ''}); give the names "
                         f"as the control file spells them")
    flat = _is_2d(control)
    return [f"--check {c}: {c} is 2-D control (no surveyed height) in {src}: it can be a check point "
            f"only in X and Y; its Z is not checked" for c in want if flat[names.index(c)]]


def _fmt(v) -> str:
    return "inf" if not np.isfinite(v) else f"{v:.1f}"


def _what(c) -> str:
    scale, rot = c[1], c[2]
    parts = []
    if scale == 2.0:
        parts.append("half-resolution copies of the images")
    elif scale == 0.5:
        parts.append("double-resolution copies of the images")
    if rot:
        parts.append(f"images displayed rotated 90 deg {'clockwise' if rot == 'cw' else 'counter-clockwise'} "
                     f"(EXIF orientation)")
    return " and ".join(parts)
