"""Are two calibrations of one camera different? (`jaxcal calib-diff A.json B.json --out DIR`)

Two jaxcal calibration.json files of the same model and resolution (lab vs in-flight, before
vs after a temperature change) are compared three ways:

* per parameter: a, b, difference b - a, combined sigma sqrt(sa^2 + sb^2) (the calibrations are
  independent) and z = difference / sigma;
* jointly: chi2 = d^T (Ca + Cb)^+ d over the parameters with a finite positive sigma in both
  files (held parameters, sigma 0 or missing, are left out), dof = the rank of Ca + Cb, found by
  an eigen-decomposition of its correlation form with a relative cut-off, p = chi2.sf(chi2, dof);
* in the image: a grid of pixels over the sensor is unprojected with A and reprojected with B;
  the displacement (px) is what the change does to image points at an unchanged pose. A small
  change of exterior orientation absorbs part of it (a principal-point shift almost entirely),
  so the displacement left after the best-fitting camera rotation is reported as well.

`compare_calibrations` is pure (loaded dicts in, numbers and arrays out); `write_diff` reads the
files and writes diff.json, diff.md and displacement.png.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
from pathlib import Path

import numpy as np

from .._fileio import atomic_write_bytes, atomic_write_json, atomic_write_text
from ..camera import cam_ray_from_img, get_model, img_from_cam, shift_pixel_origin
from ..camera.conversions import PIXEL_ORIGIN as _ORIGIN_OFFSET
from ..geometry.so3_np import quat_from_axis_angle, quat_rotate
from ..io.calibration import PIXEL_ORIGIN, calibration_arrays, load_calibration

DEFAULT_GRID = (33, 25)
"""Pixels of the displacement grid across (width) and down (height) the sensor, corners included."""
Z_FLAG = 3.0
"""|z| above this is flagged in diff.md."""
ALPHA = 0.01
"""The chi-square verdict says 'differ significantly' only for p below this."""


@dataclasses.dataclass(frozen=True)
class CalibrationDiff:
    """The comparison of calibration A with calibration B.

    Attributes:
        report: the diff.json content. Contract keys: params [{name, a, b, difference, sigma,
            z}] (sigma and z null for parameters left out of the test), chi2, dof, p_value,
            max_displacement_px, mean_displacement_px; plus model, width, height, files,
            pixel_origin, verdict, the rotation-removed displacement and notes.
        pixels: (ny, nx, 2) grid pixels in A's pixel origin.
        displacement: (ny, nx, 2) px, B's reprojection of A's ray minus the pixel; NaN where a
            pixel does not unproject (A) or reproject (B) validly.
        displacement_after_rotation: (ny, nx, 2) px, the same after the best-fitting rotation.
    """

    report: dict
    pixels: np.ndarray
    displacement: np.ndarray
    displacement_after_rotation: np.ndarray


# ----------------------------------------------------------------------------- computation


def _label(calib: dict, default: str) -> str:
    return str(calib.get("_path", default))


def _reworded(e: ValueError) -> ValueError:
    """The io loader's one-line errors start with '--calibration PATH'; here PATH is the argument."""
    return ValueError(str(e).removeprefix("--calibration "))


def _same_camera(a: dict, b: dict, name_a: str, name_b: str) -> tuple[str, int, int]:
    """(model, width, height) shared by both files; ValueError (one line) otherwise."""
    for calib, name in ((a, name_a), (b, name_b)):
        w, h = calib.get("width"), calib.get("height")
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0
                   and float(x).is_integer() for x in (w, h)):
            raise ValueError(f"{name}: needs 'width' and 'height' (the image size in px, positive "
                             f"integers) to compare image displacements, got {w!r} x {h!r}.")
    a = {**a, "width": int(a["width"]), "height": int(a["height"])}
    b = {**b, "width": int(b["width"]), "height": int(b["height"])}
    desc = {n: f"{c['model']} {c['width']}x{c['height']}" for c, n in ((a, name_a), (b, name_b))}
    if a["model"] != b["model"]:
        raise ValueError(f"{name_a} is {desc[name_a]}, {name_b} is {desc[name_b]}: convert one to the "
                         f"other's model (jaxcal.camera.conversions.convert) or compare calibrations "
                         f"of the same model.")
    if (a["width"], a["height"]) != (b["width"], b["height"]):
        raise ValueError(f"{name_a} is {desc[name_a]}, {name_b} is {desc[name_b]}: rescale one (jaxcal "
                         f"calibrate --scale-to, or jaxcal.calib.scale_to_resolution) or compare "
                         f"calibrations of the same resolution.")
    return get_model(a["model"]).name, a["width"], a["height"]


def _origin(calib: dict, name: str) -> str:
    origin = calib.get("pixel_origin", PIXEL_ORIGIN)
    if origin not in _ORIGIN_OFFSET:
        raise ValueError(f"{name}: pixel_origin {origin!r} unknown; use one of {sorted(_ORIGIN_OFFSET)}.")
    return origin


def chi_square(d: np.ndarray, cov: np.ndarray, rcond: float | None = None) -> tuple[float, int]:
    """(d^T cov^+ d, rank) with the pseudo-inverse taken on cov's correlation form.

    Scaling by sqrt(diag(cov)) first makes the cut-off independent of the parameters' units (a
    focal length in px beside k1); eigenvalues at or below `rcond` (default sqrt(eps)) times the
    largest one are dropped, and the rank is the number kept.

    Args:
        d: (n,) difference vector.
        cov: (n, n) symmetric covariance of d with a positive diagonal.
        rcond: relative eigenvalue cut-off.
    """
    d = np.asarray(d, np.float64)
    cov = np.asarray(cov, np.float64)
    if d.size == 0:
        return 0.0, 0
    if rcond is None:
        rcond = math.sqrt(np.finfo(np.float64).eps)
    s = np.sqrt(np.diag(cov))
    corr = cov / np.outer(s, s)
    w, u = np.linalg.eigh(0.5 * (corr + corr.T))
    keep = w > rcond * max(w.max(), 0.0)
    proj = u[:, keep].T @ (d / s)
    return float(np.sum(proj * proj / w[keep])), int(keep.sum())


def _displacement(model: str, params_a, params_b, pixels, rays=None, valid_a=None):
    """(displacement (..., 2), valid (...)) of B's reprojection of A's rays (optionally rotated)."""
    if rays is None:
        rays, valid_a = cam_ray_from_img(model, params_a, pixels)
        rays, valid_a = np.asarray(rays), np.asarray(valid_a)
    proj, valid_b = img_from_cam(model, params_b, rays)
    disp = np.asarray(proj) - pixels
    valid = valid_a & np.asarray(valid_b) & np.all(np.isfinite(disp), axis=-1)
    return disp, valid, rays, valid_a


def best_rotation(model: str, params_b, pixels, rays, valid_a, max_steps: int = 10):
    """The small camera rotation (axis-angle, rad) that best maps A's rays onto the pixels
    through B: Gauss-Newton on the pixel residuals, central-difference Jacobian in the rotation.

    Returns:
        (omega (3,), displacement (..., 2), valid (...)) after the rotation.
    """
    eps = np.finfo(np.float64).eps
    h = eps ** (1 / 3)  # central differences: truncation ~h^2, rounding ~eps/h

    def residual(omega):
        rot = quat_rotate(quat_from_axis_angle(omega), rays)
        disp, valid, _, _ = _displacement(model, None, params_b, pixels, rot, valid_a)
        return disp, valid

    omega = np.zeros(3)
    disp, valid = residual(omega)
    for _ in range(max_steps):
        cols, ok = [], valid
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            dp, vp = residual(omega + e)
            dm, vm = residual(omega - e)
            cols.append(((dp - dm) / (2 * h))[..., None])
            ok = ok & vp & vm
        if not ok.any():
            break
        jac = np.concatenate(cols, axis=-1)[ok].reshape(-1, 3)
        step = np.linalg.lstsq(jac, -disp[ok].reshape(-1), rcond=None)[0]
        omega = omega + step
        disp, valid = residual(omega)
        # the residual is nearly linear in a small rotation: two steps usually suffice; the
        # central-difference Jacobian leaves ~h^2 relative error, so stop well above eps
        if np.linalg.norm(step) <= eps**0.75 * (1 + np.linalg.norm(omega)):
            break
    return omega, disp, valid


def _field_stats(disp, valid) -> tuple[float | None, float | None]:
    if not valid.any():
        return None, None
    mag = np.linalg.norm(disp[valid], axis=-1)
    return float(mag.max()), float(mag.mean())


def verdict(p_value: float | None, dof: int, alpha: float = ALPHA) -> str:
    """The chi-square verdict sentence: 'differ significantly' only when p < alpha."""
    if dof == 0 or p_value is None or not math.isfinite(p_value):
        return "No chi-square test: no parameter has a finite positive sigma in both calibrations."
    if p_value < alpha:
        return f"The calibrations differ significantly (p = {p_value:.3g})."
    return f"The calibrations show no significant difference (p = {p_value:.3g})."


def compare_calibrations(a: dict, b: dict, *, grid: tuple[int, int] = DEFAULT_GRID,
                         rcond: float | None = None, alpha: float = ALPHA) -> CalibrationDiff:
    """Compare calibration B with calibration A (loaded calibration.json dicts, as returned by
    `jaxcal.io.calibration.load_calibration`).

    Args:
        a, b: calibrations of the same model and resolution; B is moved to A's pixel origin.
        grid: (nx, ny) pixels of the displacement grid across and down the sensor.
        rcond: relative eigenvalue cut-off of the chi-square pseudo-inverse (default sqrt(eps)).
        alpha: significance level of the verdict sentence.

    Returns:
        A `CalibrationDiff`.

    Raises:
        ValueError: (one line, naming both files and how to fix) different models or image
            sizes, missing image size, an unknown pixel origin, a malformed covariance.
    """
    from scipy.stats import chi2 as chi2_dist

    name_a, name_b = _label(a, "A"), _label(b, "B")
    model, width, height = _same_camera(a, b, name_a, name_b)
    names = list(get_model(model).param_names)
    try:
        mean_a, cov_a, sig_a = calibration_arrays(a)
        mean_b, cov_b, sig_b = calibration_arrays(b)
    except ValueError as e:
        raise _reworded(e) from None
    notes = []

    origin_a, origin_b = _origin(a, name_a), _origin(b, name_b)
    if origin_a != origin_b:
        shift = _ORIGIN_OFFSET[origin_a] - _ORIGIN_OFFSET[origin_b]
        mean_b = shift_pixel_origin(model, mean_b, shift)
        notes.append(f"pixel origins differ ({name_a}: {origin_a}, {name_b}: {origin_b}); {name_b}'s "
                     f"principal point moved by {shift:+g} px to {origin_a}'s origin before comparing.")

    for calib, name in ((a, name_a), (b, name_b)):
        if calib.get("covariance") is None:
            how = ("its correlation and sigma used" if calib.get("correlation") is not None
                   else "its diagonal sigma used (correlations ignored)")
            notes.append(f"{name} has no covariance: {how} for the chi-square test.")

    tested = np.isfinite(sig_a) & (sig_a > 0) & np.isfinite(sig_b) & (sig_b > 0)
    held = [n for n, t in zip(names, tested) if not t]
    if held:
        notes.append(f"left out of the test (sigma 0 or missing in one file: held fixed): "
                     f"{', '.join(held)}.")
    diag_ok = (np.diag(cov_a) > 0) & (np.diag(cov_b) > 0)
    bad_cov = [n for n, t, ok in zip(names, tested, diag_ok) if t and not ok]
    if bad_cov:
        raise ValueError(f"{name_a}, {name_b}: covariance diagonal is not positive for "
                         f"{', '.join(bad_cov)} although sigma is; fix the covariance or set sigma 0 "
                         f"for held parameters.")

    diff = mean_b - mean_a
    sigma = np.sqrt(sig_a**2 + sig_b**2)
    rows = []
    for i, n in enumerate(names):
        t = bool(tested[i])
        rows.append({"name": n, "a": float(mean_a[i]), "b": float(mean_b[i]),
                     "difference": float(diff[i]), "sigma": float(sigma[i]) if t else None,
                     "z": float(diff[i] / sigma[i]) if t else None})

    idx = np.flatnonzero(tested)
    cov = cov_a[np.ix_(idx, idx)] + cov_b[np.ix_(idx, idx)]
    chi2, dof = chi_square(diff[idx], cov, rcond)
    p_value = float(chi2_dist.sf(chi2, dof)) if dof > 0 else None
    if dof == 0:
        chi2 = None
    elif dof < idx.size:
        notes.append(f"Ca + Cb has rank {dof} of {idx.size} (eigenvalues of its correlation form "
                     f"below the relative cut-off dropped): the chi-square test has {dof} dof.")

    nx, ny = grid
    pixels, disp, disp_rot, valid, valid_rot, omega = _displacement_grid(
        model, mean_a, mean_b, width, height, grid, origin_a, name_a, name_b, notes)
    max_d, mean_d = _field_stats(disp, valid)
    max_r, mean_r = _field_stats(disp_rot, valid_rot)

    report = {
        "model": model,
        "width": width,
        "height": height,
        "files": {"a": name_a, "b": name_b},
        "pixel_origin": origin_a,
        "params": rows,
        "chi2": chi2,
        "dof": dof,
        "p_value": p_value,
        "num_tested": int(idx.size),
        "rcond": rcond if rcond is not None else math.sqrt(np.finfo(np.float64).eps),
        "alpha": alpha,
        "verdict": verdict(p_value, dof, alpha),
        "flagged": [r["name"] for r in rows if r["z"] is not None and abs(r["z"]) > Z_FLAG],
        "max_displacement_px": max_d,
        "mean_displacement_px": mean_d,
        "grid": [nx, ny],
        "num_grid_pixels_valid": int(valid.sum()),
        "rotation_removed": {
            "axis_angle_rad": omega.tolist(),
            "angle_deg": float(np.degrees(np.linalg.norm(omega))),
            "max_displacement_px": max_r,
            "mean_displacement_px": mean_r,
        },
        "displacement_convention": ("B's projection of A's ray of a grid pixel minus that pixel, px, "
                                    "same pose; rotation_removed: after the rotation of the camera "
                                    "that best absorbs it"),
        "notes": notes,
    }
    return CalibrationDiff(report, pixels, disp, disp_rot)


def _displacement_grid(model: str, mean_a, mean_b, width: int, height: int, grid, origin_a: str,
                       name_a: str, name_b: str, notes: list):
    """B's projection of A's ray of each pixel of an (nx, ny) `grid` over the sensor, in A's pixel
    origin, minus that pixel (px), as is and after the camera rotation that best absorbs it.

    Returns (pixels (ny, nx, 2), displacement (ny, nx, 2) px, displacement after the rotation,
    valid (ny, nx), valid after the rotation, rotation axis-angle (3,) rad); invalid pixels are
    NaN in the displacements and counted in `notes`.
    """
    nx, ny = grid
    off = _ORIGIN_OFFSET[origin_a]
    uu, vv = np.meshgrid(np.linspace(0.0, width - 1.0, nx) + off,
                         np.linspace(0.0, height - 1.0, ny) + off)
    pixels = np.stack([uu, vv], axis=-1)
    disp, valid, rays, valid_a = _displacement(model, mean_a, mean_b, pixels)
    omega, disp_rot, valid_rot = best_rotation(model, mean_b, pixels, rays, valid_a)
    n_bad = int((~valid).sum())
    if n_bad:
        notes.append(f"{n_bad} of {valid.size} grid pixels do not unproject with {name_a} or "
                     f"reproject with {name_b}; left out of the displacement.")
    disp = np.where(valid[..., None], disp, np.nan)
    disp_rot = np.where(valid_rot[..., None], disp_rot, np.nan)
    return pixels, disp, disp_rot, valid, valid_rot, omega


# ----------------------------------------------------------------------------- outputs


def _num(x, fmt=".6g") -> str:
    return "-" if x is None else format(x, fmt)


def diff_markdown(diff: CalibrationDiff) -> str:
    """diff.md: the parameter table (|z| > 3 flagged), the chi-square verdict, the displacement."""
    r = diff.report
    rot = r["rotation_removed"]
    lines = [f"# Calibration difference: {r['files']['b']} vs {r['files']['a']}", "",
             f"{r['model']} {r['width']}x{r['height']} px, pixel origin {r['pixel_origin']}; "
             f"difference = B - A with A = {r['files']['a']}, B = {r['files']['b']}; "
             f"sigma = sqrt(sa^2 + sb^2).", "",
             "| parameter | A | B | B - A | sigma | z | |", "|---|---|---|---|---|---|---|"]
    for p in r["params"]:
        flag = f"**\\|z\\| > {Z_FLAG:g}**" if p["z"] is not None and abs(p["z"]) > Z_FLAG else (
            "not tested" if p["z"] is None else "")
        lines.append(f"| {p['name']} | {_num(p['a'], '.8g')} | {_num(p['b'], '.8g')} | "
                     f"{_num(p['difference'], '.4g')} | {_num(p['sigma'], '.4g')} | "
                     f"{_num(p['z'], '.2f')} | {flag} |")
    lines += ["", "## Chi-square test", ""]
    if r["dof"]:
        lines.append(f"chi2 = {r['chi2']:.4g} on {r['dof']} dof (rank of Ca + Cb over "
                     f"{r['num_tested']} tested parameters). {r['verdict']}")
    else:
        lines.append(r["verdict"])
    nx, ny = r["grid"]
    lines += ["", "## Image displacement", ""]
    if r["max_displacement_px"] is None:
        lines.append("No grid pixel could be unprojected with A and reprojected with B.")
    else:
        lines.append(f"Over a {nx} x {ny} grid of the sensor, A's rays reprojected with B move by "
                     f"max {r['max_displacement_px']:.4g} px, mean {r['mean_displacement_px']:.4g} px "
                     f"(same pose). After removing the best-fitting camera rotation "
                     f"({rot['angle_deg']:.3g} deg), the part no change of exterior orientation "
                     f"absorbs: max {_num(rot['max_displacement_px'], '.4g')} px, mean "
                     f"{_num(rot['mean_displacement_px'], '.4g')} px. Figure: displacement.png.")
    if r["notes"]:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in r["notes"]]
    return "\n".join(lines) + "\n"


def plot_displacement(diff: CalibrationDiff, path: str | os.PathLike) -> None:
    """displacement.png: magnitude as a colour map with the displacement as arrows (magnified),
    before and after removing the best-fitting rotation; axes and colourbars in px."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    r = diff.report
    w, h = r["width"], r["height"]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), dpi=100)
    uu, vv = diff.pixels[..., 0], diff.pixels[..., 1]
    panels = ((diff.displacement, r["max_displacement_px"], r["mean_displacement_px"], "A -> B"),
              (diff.displacement_after_rotation, r["rotation_removed"]["max_displacement_px"],
               r["rotation_removed"]["mean_displacement_px"], "after best rotation"))
    for ax, (disp, mx, mean, what) in zip(axes, panels):
        mag = np.ma.masked_invalid(np.linalg.norm(disp, axis=-1))
        mesh = ax.pcolormesh(uu, vv, mag, shading="gouraud", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="|displacement| (px)")
        top = mx if mx else 0.0
        scale = 0.06 * max(w, h) / top if top > 0 else 1.0
        ax.quiver(uu, vv, np.nan_to_num(disp[..., 0]) * scale, np.nan_to_num(disp[..., 1]) * scale,
                  angles="xy", scale_units="xy", scale=1, color="white", width=0.0025)
        ax.set_xlim(uu.min(), uu.max())
        ax.set_ylim(vv.max(), vv.min())  # image v points down
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.set_title(f"{what}: max {_num(mx, '.3g')} px, mean {_num(mean, '.3g')} px "
                     f"(arrows x{scale:.3g})", fontsize=10)
    fig.suptitle(f"{r['model']} {w}x{h}: {Path(r['files']['b']).name} vs {Path(r['files']['a']).name}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_diff(out_dir: str | os.PathLike, a, b, *, grid: tuple[int, int] = DEFAULT_GRID,
               rcond: float | None = None, alpha: float = ALPHA) -> CalibrationDiff:
    """Compare calibration files A and B and write DIR/diff.json, diff.md, displacement.png.

    Args:
        out_dir: output folder (created; files written atomically).
        a, b: calibration.json paths, or dicts already loaded by `load_calibration`.
        grid, rcond, alpha: as `compare_calibrations`.

    Returns:
        The `CalibrationDiff`; nothing is written when reading or comparing fails.

    Raises:
        ValueError: one line: a missing or malformed file, or calibrations that cannot be compared.
    """
    loaded = []
    for c in (a, b):
        if isinstance(c, dict):
            loaded.append(c)
            continue
        try:
            loaded.append(load_calibration(c))
        except ValueError as e:
            raise _reworded(e) from None
    diff = compare_calibrations(*loaded, grid=grid, rcond=rcond, alpha=alpha)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "diff.json", diff.report)
    atomic_write_text(out / "diff.md", diff_markdown(diff))
    plot_displacement(diff, out / "displacement.png")
    return diff
