"""A real block with ground control, from a COLMAP model to a georeferenced, checked result:
what `jaxcal adjust MODEL_DIR --gcp FILE` and `jaxcal sfm IMAGES --gcp FILE` run.

`load_block(model_dir, gcp=..., positions=..., ...)` reads the model, the control file (any
format jaxcal.io.gcp reads) and camera positions, puts them in one local frame (the GCP CRS, via
pyproj; `jaxcal.io.crs.LocalFrame`), checks the control against the block
(jaxcal.block.control) and prepares the shared problem (jaxcal.block.adjust). `adjust_block`
adjusts it (plus leave-one-out when asked), and `write_block_outputs` writes report.json (the
Contract keys first), report.md, report.html, PNGs, the adjusted model (COLMAP, coordinates in
the GCP CRS) and the exports, built in a temporary sibling folder and swapped in whole.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np


@dataclasses.dataclass
class LoadedBlock:
    """Everything read for one block: the prepared problem, its frame, control diagnosis, the
    model folder and the notes of what was read and changed."""

    prep: object
    frame: object | None
    diagnosis: object | None
    model_dir: Path
    crs: str | None
    notes: list
    images_total: int
    initial_intrinsics: np.ndarray
    exif_prior: dict | None = None
    positions: dict | None = None
    gcp_accuracy: str = "estimate"  # "estimate" (variance components) or "file"


def read_positions(path, frame=None):
    """Camera positions (RTK/PPK logs, or any GNSS list) from a text/CSV file.

    Lines: ``image_name, X, Y, Z[, sigma_xy, sigma_z]`` (commas or whitespace; ``#`` comments; a
    header row of non-numbers is skipped). An optional first line ``CRS <text>`` names the
    coordinate system (default EPSG:4326; for a geographic CRS the columns are latitude,
    longitude (degrees) and height (m)). Returns dict(names, xyz (n, 3) in that CRS, sigma (n, 2)
    or None, crs). Raises FormatError naming file:line.
    """
    from ..io._errors import FormatError

    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "positions file does not exist")
    crs, names, xyz, sig = "EPSG:4326", [], [], []
    for ln, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        if s.upper().startswith("CRS ") and not names:
            crs = s[4:].strip()
            continue
        tok = [t for t in s.replace(",", " ").replace(";", " ").split() if t]
        try:
            vals = [float(t) for t in tok[1:]]
        except ValueError:
            if not names:
                continue  # header row
            raise FormatError(path, ln, "expected 'image_name X Y Z [sigma_xy sigma_z]' with numbers",
                              token=s[:60]) from None
        if len(vals) not in (3, 5) or not all(np.isfinite(vals)):
            raise FormatError(path, ln, "expected 'image_name X Y Z [sigma_xy sigma_z]' (4 or 6 "
                              "finite values)", token=s[:60])
        names.append(tok[0])
        xyz.append(vals[:3])
        sig.append(vals[3:] if len(vals) == 5 else [np.nan, np.nan])
    if not names:
        raise FormatError(path, None, "no positions found")
    sig = np.asarray(sig, np.float64)
    return dict(names=tuple(names), xyz=np.asarray(xyz, np.float64), crs=crs,
                sigma=None if np.all(np.isnan(sig)) else sig)


def load_block(model_dir, *, gcp=None, check=(), gcp_sigma=None, positions=None,
               position_sigma=(5.0, 10.0), marker_sigma_px=None, calibration=None,
               calibration_mode=None, exif_prior=None, images_total=None, progress=None,
               gcp_accuracy=None):
    """Read and prepare a block (module docstring). positions: a file path (read_positions) or a
    dict(names, lat, lon, h) of EXIF GPS; position_sigma: (xy, z) m where the file gives none.
    gcp_accuracy: "estimate" (the GCP sigmas are variance components), "file" (the file's or
    gcp_sigma's) or None: "file" where the file states accuracies or gcp_sigma is given, else
    "estimate". Returns LoadedBlock. Raises ValueError (one line) for bad input."""
    from ..block.estimation import ACCURACY

    if gcp_accuracy is not None and gcp_accuracy not in ACCURACY:
        raise ValueError(f"--gcp-accuracy {gcp_accuracy!r}: use one of {', '.join(ACCURACY)}")
    from ..io.colmap import read_colmap
    from ..io.gcp import read_control_file
    from ..block.adjust import prepare_block
    from ..block.control import check_roles, detect_2d_control, diagnose_control

    progress = progress or (lambda msg: None)
    model_dir = Path(model_dir)
    notes = []
    try:
        problem = read_colmap(model_dir)
    except (FileNotFoundError, ValueError) as e:
        raise ValueError(f"MODEL_DIR {model_dir}: {e}") from None
    init_intr = np.asarray(problem.intrinsics, np.float64).copy()
    if calibration is not None:
        from ..io.calibration import apply_calibration, load_calibration

        calib = load_calibration(calibration)
        problem, _ = apply_calibration(problem, calib, calibration_mode)
    n_unreg = len(problem.meta.get("colmap", {}).get("unregistered_images", ()))
    total = images_total if images_total is not None else problem.num_images + n_unreg

    control = frame = diag = None
    crs = None
    if gcp is not None:
        control = read_control_file(gcp)
        check = tuple(check or ())
        for w in check_roles(control, check):  # ValueError for a name not in the file
            notes.append(w)
        control, flat = detect_2d_control(control)
        notes.extend(flat)
        if control.pixels_normalized:  # OpenSfM: normalized coordinates -> the block's pixels
            from ..io.gcp import control_pixels
            from ..block.control import match_images

            img = match_images(problem.image_names or (), control.obs_image_name)
            control = dataclasses.replace(control, obs_pixels=control_pixels(problem, control, img),
                                          pixels_normalized=False)
        if gcp_accuracy is None:
            gcp_accuracy = ("file" if gcp_sigma is not None or control.sigma_given
                            else "estimate")
        frame = _frame_for(control)
        crs = control.crs
        control = dataclasses.replace(control, xyz=frame.to_local(np.asarray(control.xyz, np.float64)))
        control, diag = diagnose_control(problem, control)
        _check_bounds(control, problem, gcp)
        for w in diag.warnings:
            progress(f"control: {w}")
        if len(diag.usable) < 3 and positions is None:
            notes.append(f"only {len(diag.usable)} usable GCPs (>= 3 needed for a datum) and no camera "
                         f"positions: the block is adjusted as a free network; GCP residuals then "
                         f"measure the fit of a similarity only")
    pos_info = None
    if positions is not None:
        problem, pos_info, frame = _attach_positions(problem, positions, frame, position_sigma, notes)
        if crs is None and frame is not None:  # no GCPs: results are in the frame's map CRS
            w = frame.work_crs
            crs = w.to_string() if hasattr(w, "to_string") else str(w)
    prep = prepare_block(problem, control, diag, marker_sigma_px=marker_sigma_px, check=check,
                         gcp_sigma=gcp_sigma)
    return LoadedBlock(prep=prep, frame=frame, diagnosis=diag, model_dir=model_dir, crs=crs,
                       notes=notes, images_total=total, initial_intrinsics=init_intr,
                       exif_prior=exif_prior, positions=pos_info,
                       gcp_accuracy=gcp_accuracy or "estimate")


def _frame_for(control):
    from ..io.crs import LocalFrame, parse_crs

    if control.crs is None:
        return _IdentityFrame(np.round(np.asarray(control.xyz, np.float64).mean(0)))
    crs = parse_crs(control.crs, getattr(control, "source", None), 1)
    return LocalFrame.for_points(crs, np.asarray(control.xyz, np.float64))


@dataclasses.dataclass(frozen=True)
class _IdentityFrame:
    """A local Cartesian frame without a CRS: coordinates minus an origin."""

    origin: np.ndarray
    crs: object = None

    def to_local(self, xyz):
        return np.asarray(xyz, np.float64) - self.origin

    def from_local(self, xyz):
        return np.asarray(xyz, np.float64) + self.origin


def _check_bounds(control, problem, path):
    """A control pixel outside its image -> ValueError naming file:line."""
    from ..block.control import match_images

    img = match_images(problem.image_names or (), control.obs_image_name)
    lines = getattr(control, "obs_line", None)
    sizes = np.asarray(problem.camera_sizes)[np.asarray(problem.image_camera)]
    for k in np.flatnonzero(img >= 0):
        w, h = sizes[img[k]]
        u, v = control.obs_pixels[k]
        if not (0 <= u <= w and 0 <= v <= h):
            where = f"{path}:{int(lines[k])}" if lines is not None and lines[k] else str(path)
            raise ValueError(f"{where}: pixel ({u:.1f}, {v:.1f}) of {control.names[control.obs_point[k]]} "
                             f"lies outside image {control.obs_image_name[k]} ({w} x {h} px); fix the "
                             f"pixel coordinates (measured on another image size?)")


def _attach_positions(problem, positions, frame, sigma, notes):
    """Camera-position priors in the block's frame (created from the positions when the block
    has no GCP frame). Returns (problem, info dict, frame)."""
    from ..io.crs import LocalFrame, parse_crs

    if isinstance(positions, dict) and "lat" in positions:  # EXIF GPS
        names = positions["names"]
        lat, lon, h = (np.asarray(positions[k], np.float64) for k in ("lat", "lon", "h"))
        if frame is None or getattr(frame, "crs", None) is None:
            frame = LocalFrame.for_wgs84(lat[np.isfinite(lat)], lon[np.isfinite(lon)], h[np.isfinite(h)])
        local = frame.from_wgs84(lat, lon, h)
        sig = np.tile([sigma[0], sigma[1]], (len(names), 1)).astype(float)
        src, pcrs = "EXIF GPS", "EPSG:4326"
    else:
        rd = read_positions(positions)
        names = rd["names"]
        pcrs = parse_crs(rd["crs"], positions, 1)
        xyz = rd["xyz"]
        if pcrs.is_geographic:
            lat, lon, h = xyz[:, 0], xyz[:, 1], xyz[:, 2]
            if frame is None or getattr(frame, "crs", None) is None:
                frame = LocalFrame.for_wgs84(lat, lon, h)
            local = frame.from_wgs84(lat, lon, h)
        else:
            if frame is None or getattr(frame, "crs", None) is None:
                frame = LocalFrame.for_points(pcrs, xyz)
            if not pcrs.equals(frame.crs):
                from pyproj import Transformer

                tr = Transformer.from_crs(pcrs, frame.crs, always_xy=True)
                xyz = np.stack(tr.transform(xyz[:, 0], xyz[:, 1], xyz[:, 2]), -1)
            local = frame.to_local(xyz)
        sig = rd["sigma"] if rd["sigma"] is not None else np.tile([sigma[0], sigma[1]], (len(names), 1))
        src, pcrs = str(positions), rd["crs"]
    by = {}
    import os

    for i, n in enumerate(names):
        by[n] = i
        by.setdefault(os.path.basename(n), i)
    pri = np.zeros((problem.num_images, 3))
    psig = np.full((problem.num_images, 3), np.inf)
    missing = []
    for i, n in enumerate(problem.image_names):
        j = by.get(n, by.get(os.path.basename(n)))
        if j is None or not np.all(np.isfinite(local[j])):
            missing.append(n)
            continue
        pri[i] = local[j]
        psig[i] = (sig[j][0], sig[j][0], sig[j][1])
    n_ok = problem.num_images - len(missing)
    if missing:
        notes.append(f"{len(missing)} of {problem.num_images} images have no camera position "
                     f"({', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''})")
    if n_ok < 3:
        raise ValueError(f"--positions {src}: only {n_ok} of the block's images have a position; "
                         f">= 3 are needed (image names must match the model's)")
    info = dict(source=src, crs=str(pcrs), images=n_ok,
                height_note=("GNSS heights are taken as given (EXIF GPS altitude is ellipsoidal or "
                             "above sea level depending on the receiver); a constant offset from "
                             "the GCP heights (geoid undulation, antenna height) shows as the mean "
                             "dZ of the camera positions below"))
    return problem.replace(position_prior_xyz=pri, position_prior_sigma=psig), info, frame


def adjust_block(block: LoadedBlock, *, refine_intrinsics=None, check_loo=False, options=None,
                 progress=None, snooping=True, alpha=0.001, camera_model=None):
    """Adjust the block with the file's roles: variance components and data snooping
    (jaxcal.block.estimation; `snooping`, `alpha`), the camera-model tests and, with
    camera_model="auto", the smallest sufficient model (jaxcal.block.camera_model), then
    leave-one-out when asked, with the estimated weights and rejections.
    Returns dict(run, estimation, camera_model, loo_rows, loo_rmse, times)."""
    from ..camera import get_model
    from ..block.adjust import block_options, leave_one_out
    from ..block.estimation import adjust_estimated

    progress = progress or (lambda msg: None)
    prep = block.prep
    if refine_intrinsics is None:
        refine_intrinsics = "all"
    if prep.problem.intrinsic_prior_mean is not None and np.all(np.isinf(
            np.diagonal(prep.problem.intrinsic_prior_cov, axis1=1, axis2=2))):
        prior = None
    else:
        prior = (prep.problem.intrinsic_prior_mean, prep.problem.intrinsic_prior_cov)
    options = options or block_options()
    times = {}
    n_gcp = sum(1 for r in prep.default_roles.values() if r in ("gcp", "2d"))
    progress(f"adjusting: {prep.problem.num_images} images, {prep.num_tie_points} tie points, "
             f"{len(prep.names)} control points ({n_gcp} GCPs), {get_model(prep.problem.model).name} "
             f"intrinsics {refine_intrinsics if refine_intrinsics else 'held'}")
    t0 = time.perf_counter()

    def adjust(prep_, **kw):  # kw: a candidate model's refine_intrinsics (camera_model)
        return adjust_estimated(prep_, accuracy=block.gcp_accuracy if prep_.names else "file",
                                snooping=snooping and bool(prep_.names), alpha=alpha,
                                options=options, progress=progress,
                                **{"refine_intrinsics": refine_intrinsics, "intrinsic_prior": prior,
                                   **kw})

    cam = None
    if camera_model is not None and refine_intrinsics != ():
        from ..block.camera_model import select_camera_model

        if prior is not None and camera_model != prep.problem.model:
            raise ValueError(f"--camera-model {camera_model} with a pre-calibration prior: the "
                             f"prior is in {prep.problem.model}'s parameters; use the "
                             f"calibration's model or --calibration-mode fixed")
        cam = select_camera_model(prep, adjust, camera_model=camera_model, progress=progress)
        est = cam.pop("estimation")
        prep = cam.pop("prep")
        block.prep = prep
        block.initial_intrinsics = np.asarray(cam.pop("initial_intrinsics"), np.float64)
    else:
        est = adjust(prep)
    run = est.run
    times["adjustment"] = time.perf_counter() - t0
    progress(f"{run.result.summary.brief()} ({times['adjustment']:.1f} s, {len(est.steps)} "
             f"solves, {sum(est.steps)} LM steps)")
    loo_rows, loo_rmse = [], None
    if check_loo:
        has_pos = prep.problem.position_prior_sigma is not None
        if n_gcp < 4 and not has_pos:
            progress(f"leave-one-out skipped: {n_gcp} GCPs; each run needs >= 3 others for a datum "
                     f"(or camera-position priors)")
            loo_rmse = None
        else:
            t0 = time.perf_counter()
            loo_rows, loo_rmse, _ = leave_one_out(
                prep, progress=progress, refine_intrinsics=refine_intrinsics, roles=run.roles,
                options=dataclasses.replace(options, covariance=False), intrinsic_prior=prior,
                start=run.result.problem, sigma_factors=est.sigma_factors,
                excluded_obs=est.excluded_obs)
            times["leave_one_out"] = time.perf_counter() - t0
    return dict(run=run, estimation=est, camera_model=cam, loo_rows=loo_rows, loo_rmse=loo_rmse,
                times=times)


def write_block_outputs(block: LoadedBlock, outcome: dict, out: Path, *, title: str,
                        extra: dict | None = None, exif: dict | None = None,
                        model_dirname: str = "adjusted", point_covariance: bool = False) -> dict:
    """Write report.json/.md/.html, PNGs, the adjusted COLMAP model (georeferenced) in
    out/`model_dirname` and exports/ into `out` (an empty folder: the caller swaps it in);
    with `point_covariance` also point_sigmas.npy (n_points, 3), every point's posterior sigma
    along X, Y, Z in the block frame (m; NaN where held or inestimable; tie points first, then
    the control points). Returns the report dict."""
    from .._fileio import atomic_write_json, atomic_write_npy, atomic_write_text

    sig = outcome["run"].result.point_sigmas() if point_covariance else None
    if point_covariance and sig is None:
        why = outcome["run"].result.summary.covariance_warning or "it was not computed"
        raise ValueError(f"point sigmas need the posterior covariance: {why}; leave out "
                         "--point-covariance.")
    from ..io.colmap import write_colmap
    from ..io.exports import write_block_exports
    from ..report.html import write_html
    from ..block.report import block_report, group_sigma_cov, report_markdown, write_block_figures

    t0 = time.perf_counter()
    rep = block_report(block, outcome, title=title, extra=extra)
    res = outcome["run"].result
    p = res.problem
    frame = block.frame
    if frame is not None:
        rep["frame"] = {"origin": np.asarray(frame.origin).tolist(),
                        "work_crs": str(getattr(frame, "work_crs", None) or block.crs),
                        "note": f"{model_dirname}/ and exports/points.ply are in work_crs (map "
                                f"coordinates, m)"}
    figs = write_block_figures(block, outcome, rep, out)
    md = report_markdown(rep, figs)
    adjusted = p if frame is None else p.replace(origin=np.asarray(frame.origin, np.float64))
    write_colmap(adjusted, out / model_dirname, "bin", reference=block.model_dir)
    rep["adjusted_model"] = model_dirname
    prep = block.prep
    g0 = next((g for g in res.intrinsics_report or [] if g["camera"] == 0), None)
    from ..camera import get_model

    sigma, cov = group_sigma_cov(list(get_model(p.model).param_names), g0)
    colors = p.meta.get("colmap", {}).get("colors")
    pts = np.asarray(p.points)[:prep.num_tie_points]
    if frame is not None:
        pts = pts + np.asarray(frame.origin)
    w, h = (np.asarray(p.camera_sizes)[0] if p.camera_sizes is not None else (0, 0))
    try:
        files = write_block_exports(out, model=p.model, width=int(w), height=int(h),
                                    params=np.asarray(p.intrinsics)[0], sigma=sigma, covariance=cov,
                                    rms_px=rep["rms_px"], points_xyz=pts,
                                    points_rgb=None if colors is None else np.asarray(colors)[:len(pts)],
                                    make=(exif or {}).get("make", "unknown"),
                                    camera_model_name=(exif or {}).get("model", "unknown"))
        rep["exports"] = {k: str(Path(v).relative_to(out)) for k, v in files.items()}
    except ValueError as e:
        rep["exports"] = {"error": str(e)}
    rep["times_s"]["report"] = time.perf_counter() - t0
    atomic_write_json(out / "report.json", rep)
    if point_covariance:
        atomic_write_npy(out / "point_sigmas.npy", sig)
    atomic_write_text(out / "report.md", md)
    write_html(out / "report.html", md, out, title)
    return rep


def adjust_with_control(model_dir, out_dir, *, gcp=None, check=(), check_loo=False, gcp_sigma=None,
                        positions=None, position_sigma=(5.0, 10.0), marker_sigma_px=None,
                        calibration=None, calibration_mode=None, refine_intrinsics=None,
                        loss=None, loss_scale_px=None, max_steps=None, overwrite=False,
                        title="jaxcal adjust: block report", extra=None, exif=None,
                        images_total=None, progress=None, gcp_accuracy=None, snooping=True,
                        snooping_alpha=0.001, camera_model=None, point_covariance=False) -> dict:
    """`jaxcal adjust MODEL_DIR --gcp FILE ...`: load, adjust (and leave-one-out), write the
    outputs into `out_dir` built aside and swapped in whole. Returns the report dict.

    loss, loss_scale_px: the tie points' robust loss; None (what `jaxcal adjust` passes without
    --loss) keeps the block's (`jaxcal.block.adjust.BLOCK_LOSS`, scale in sigmas, so
    `loss_scale_px` is then unused).
    max_steps None: the block's. calibration_mode "fixed" holds the intrinsics whatever
    `refine_intrinsics` says. point_covariance: also write point_sigmas.npy
    (`write_block_outputs`)."""
    from .._fileio import OutputFolder

    folder = OutputFolder(out_dir, overwrite)
    folder.check()  # before any work
    block = load_block(model_dir, gcp=gcp, check=check, gcp_sigma=gcp_sigma, positions=positions,
                       position_sigma=position_sigma, marker_sigma_px=marker_sigma_px,
                       calibration=calibration, calibration_mode=calibration_mode,
                       images_total=images_total, progress=progress, gcp_accuracy=gcp_accuracy)
    if calibration_mode == "fixed":
        refine_intrinsics = ()
    from ..block.adjust import block_options

    if loss is None:  # a controlled block stays robust unless a loss is asked for
        loss_scale_px = None
    options = block_options(loss=loss, loss_scale_px=loss_scale_px, max_steps=max_steps)
    outcome = adjust_block(block, refine_intrinsics=refine_intrinsics, check_loo=check_loo,
                           options=options, progress=progress, snooping=snooping,
                           alpha=snooping_alpha, camera_model=camera_model)
    with folder as tmp:
        rep = write_block_outputs(block, outcome, tmp, title=title, extra=extra, exif=exif,
                                  point_covariance=point_covariance)
    return rep
