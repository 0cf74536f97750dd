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
similarity (Umeyama): a GCP far off that fit (a wrong coordinate, a mislabelled target) is
flagged. All findings come back as `ControlDiagnosis` (JSON-able, with one-line warnings).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..geometry.similarity import umeyama

# candidate pixel conventions: (name, scale, rotation); rotation "cw" means the pixels were
# measured on an image displayed rotated 90 deg clockwise (EXIF orientation 6), "ccw" EXIF 8
CANDIDATES = (("as given", 1.0, None), ("scaled x2", 2.0, None), ("scaled x0.5", 0.5, None),
              ("rotated cw", 1.0, "cw"), ("rotated ccw", 1.0, "ccw"),
              ("scaled x2, rotated cw", 2.0, "cw"), ("scaled x2, rotated ccw", 2.0, "ccw"))


@dataclasses.dataclass
class ControlDiagnosis:
    """What was found in a control file against one block, and what was done about it.

    pixel_convention: the chosen candidate's name; candidates: {name: median RMS px};
    per_point: one dict per control point (name, role, observations, used_observations,
    absent_images, ray_rms_px, helmert_residual_m, status); skipped: [(point, image, line)] of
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
    against `problem` (module docstring). Returns (control with the chosen pixel convention
    applied, ControlDiagnosis)."""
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
    views = np.bincount(control.obs_point[k_ok], minlength=n)
    img_views = np.array([len(set(img_idx[k_ok][control.obs_point[k_ok] == g])) for g in range(n)])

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
        _, rms, _ = triangulate_control(problem, img_idx[k_ok], px, control.obs_point[k_ok], n)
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
    px_all = control.obs_pixels.copy()
    if chosen[0] != "as given":
        px_all[k_ok] = transform_pixels(control.obs_pixels[k_ok], chosen[1], chosen[2],
                                        sizes[:, 0], sizes[:, 1])
    fixed = dataclasses.replace(control, obs_pixels=px_all)
    X, rms, _ = triangulate_control(problem, img_idx[k_ok], px_all[k_ok], control.obs_point[k_ok], n)

    status = []
    finite = rms[(img_views >= 2) & np.isfinite(rms)]
    med = float(np.median(finite)) if finite.size else np.inf
    for g in range(n):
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
    ok = np.array([s == "ok" for s in status])
    helmert = np.full(n, np.nan)
    use = np.flatnonzero(ok & gcp)
    if len(use) >= 3:
        s, R, t = umeyama(X[use], np.asarray(control.xyz)[use])
        d = np.linalg.norm(s * X[ok] @ R.T + t - np.asarray(control.xyz)[ok], axis=1)
        helmert[ok] = d
        med_h = float(np.median(helmert[use]))
        sig_med = float(np.median(np.asarray(control.sigma)[use]))
        if med_h > 10 * sig_med:
            warnings.append(f"the GCPs' rays fit their surveyed coordinates by a similarity only to "
                            f"{med_h:.2f} m (median over {len(use)} GCPs) while their sigma is "
                            f"{sig_med:.3g} m: the coordinates or the image measurements are unreliable "
                            f"at that level, and the adjustment bends the block to fit them; trust "
                            f"the check-point figures, not the GCP residuals")
        for g in np.flatnonzero(ok):
            if len(use) >= 4 and helmert[g] > helmert_factor * max(med_h, 3 * float(np.max(control.sigma[g]))):
                warnings.append(f"control point {names[g]}: {helmert[g]:.2f} m from the similarity fit of "
                                f"the other GCPs' rays (median {med_h:.2f} m): a wrong coordinate or a "
                                f"mislabelled target? kept; check it")
    for g in range(n):
        if status[g].startswith("rejected") or (status[g] != "ok" and views[g]):
            warnings.append(f"control point {names[g]}: {status[g]}; not used")
    if np.isfinite(med) and med > 5.0:
        warnings.append(f"GCP rays meet only to {med:.1f} px (median RMS over GCPs): the GCP image "
                        f"measurements are rough; their observations are weighted by that figure")
    per_point = []
    for g in range(n):
        absent = sorted({control.obs_image_name[k] for k in np.flatnonzero(~found)
                         if control.obs_point[k] == g})
        per_point.append(dict(name=names[g], role="check" if not gcp[g] else "gcp",
                              observations=int(np.sum(control.obs_point == g)),
                              used_observations=int(views[g]), images=int(img_views[g]),
                              absent_images=absent, ray_rms_px=float(rms[g]),
                              helmert_residual_m=float(helmert[g]), status=status[g]))
    diag = ControlDiagnosis(pixel_convention=chosen[0], candidates=cands, per_point=per_point,
                            skipped=skipped, warnings=warnings,
                            usable=[names[g] for g in np.flatnonzero(ok)])
    return fixed, diag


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
