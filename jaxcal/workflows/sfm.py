"""COLMAP structure from motion on a folder of images, then jaxcal's adjuster (`jaxcal sfm`).

Stages (one `progress` line each): EXIF camera prior (focal from focal length in mm and sensor
size, see jaxcal.io.exif), pycolmap SIFT extraction (one shared camera, --max-size caps the image side
used for detection; keypoints stay in full-resolution pixels), matching (exhaustive up to
--exhaustive-max images, else spatial on EXIF GPS when every image has it, else sequential),
incremental mapping, then a jaxcal self-calibrating adjustment of the largest model (all
intrinsics of the camera model refined, Cauchy loss 2 px): with EXIF GPS in every image the
camera positions become priors (--gps-sigma, default 5 m / 10 m) in a local east-north-up frame
and the datum is Gauge.controlled(); otherwise a free network (Gauge.first_pose_and_scale).

Writes out_dir/database.db, out_dir/sparse/ (COLMAP's models), out_dir/model/ (jaxcal-adjusted,
binary) and out_dir/sfm.json (images registered, points, observations, RMS before/after, stage
times). The adjustment is jaxcal.workflows.block's: with --gcp the GCPs (and check points,
leave-one-out) define the datum with the GPS priors, and the quality report
(report.json/.md/.html, PNGs, adjusted/ georeferenced, exports/) is written into out_dir.
`sfm_to_folder` (what `jaxcal sfm` runs) builds out_dir aside and swaps it in whole.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .._fileio import atomic_write_json

IMAGE_EXT = (".jpg", ".jpeg", ".png", ".tif", ".tiff")


def sfm(images_dir, out_dir, *, max_size=1600, max_features=4096, camera_model="SIMPLE_RADIAL",
        matcher="auto", exhaustive_max=40, threads=-1, adjust=True, gps_sigma=(5.0, 10.0),
        gcp=None, check=(), check_loo=False, gcp_sigma=None, calibration=None, calibration_mode=None,
        verbose=False, progress=None, adjust_camera_model=None, gcp_accuracy=None, snooping=True,
        snooping_alpha=0.001) -> dict:
    """Run the pipeline of the module docstring in `out_dir` (an existing folder); returns the
    sfm.json dict. `progress(msg)` receives one line per stage (default: silent).
    camera_model "auto": SfM with SIMPLE_RADIAL, then the adjustment tests the additional
    parameters (adjust_camera_model "auto"). adjust_camera_model, gcp_accuracy, snooping,
    snooping_alpha: the adjustment's camera-model selection and control statistics
    (jaxcal.workflows.block.adjust_block)."""
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    if camera_model == "auto":  # COLMAP needs one model to start from; the adjustment picks
        camera_model, adjust_camera_model = "SIMPLE_RADIAL", "auto"

    progress = progress or (lambda msg: None)
    pycolmap.logging.minloglevel = 0 if verbose else 3  # COLMAP's log only with --verbose (its errors become ours)
    images_dir, out = Path(images_dir), Path(out_dir)
    if gcp is not None:
        from ..io.gcp import read_control_file

        read_control_file(gcp)  # a malformed file fails now, not after the mapping
    if not images_dir.is_dir():
        raise ValueError(f"IMAGES_DIR {images_dir} is not a folder.")
    names = sorted(p.name for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_EXT)
    if len(names) < 2:
        raise ValueError(f"{images_dir}: found {len(names)} images ({', '.join(IMAGE_EXT)}); SfM needs >= 2.")
    times = {}
    t_all = time.perf_counter()
    priors, reader, prior, has_gps = _camera_prior(images_dir, names, camera_model, progress)
    matcher = _extract_and_match(out / "database.db", images_dir, names, reader, has_gps, times,
                                 progress, max_size=max_size, max_features=max_features,
                                 matcher=matcher, exhaustive_max=exhaustive_max, threads=threads)
    sparse, best_key, report = _map(out, images_dir, names, times, progress, threads=threads,
                                    matcher=matcher, max_size=max_size, prior=prior)
    if adjust:
        _adjust(report, out, sparse / str(best_key), names, priors, prior, has_gps, times, progress,
                gps_sigma=gps_sigma, gcp=gcp, check=check, check_loo=check_loo, gcp_sigma=gcp_sigma,
                calibration=calibration, calibration_mode=calibration_mode,
                adjust_camera_model=adjust_camera_model, gcp_accuracy=gcp_accuracy,
                snooping=snooping, snooping_alpha=snooping_alpha)
    times["total"] = time.perf_counter() - t_all
    report["time_s"] = times
    atomic_write_json(out / "sfm.json", report)
    return report


def sfm_to_folder(images_dir, out_dir, *, overwrite=False, calibration=None, **kwargs) -> dict:
    """`sfm` into `out_dir` built aside and swapped in whole (`jaxcal._fileio.OutputFolder`), so
    a failed run leaves COLMAP's database and models nowhere; sfm.json's paths name `out_dir`.

    A calibration file is read first and `out_dir` checked next (a file, a non-empty folder
    without `overwrite`, an unwritable place), both before the long extraction and mapping.
    `kwargs`: those of `sfm`. Returns the sfm.json dict; ValueError (one line) for bad input.
    """
    from .._fileio import OutputFolder

    if calibration is not None:
        from ..io.calibration import load_calibration

        load_calibration(calibration)  # a bad file fails now, not after the mapping
    folder = OutputFolder(out_dir, overwrite)
    folder.check()
    out = folder.out
    with folder as tmp:
        report = _relocated(sfm(images_dir, tmp, calibration=calibration, **kwargs), str(tmp),
                            str(out.absolute()))
        atomic_write_json(tmp / "sfm.json", report)  # paths as they will be after the swap
    return report


def _relocated(obj, old: str, new: str):
    """The sfm.json dict with paths inside the temporary build folder pointing at the output."""
    if isinstance(obj, dict):
        return {k: _relocated(v, old, new) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_relocated(v, old, new) for v in obj]
    return obj.replace(old, new) if isinstance(obj, str) else obj


def _camera_prior(images_dir: Path, names, camera_model, progress):
    """(EXIF priors per image, pycolmap reader options with the focal prior, the camera-prior
    dict of sfm.json, whether every image has GPS). ValueError for images of several sizes."""
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    from ..io.exif import read_exif_prior

    priors = [read_exif_prior(images_dir / n) for n in names]
    sizes = {(p.width, p.height) for p in priors}
    if len(sizes) > 1:
        raise ValueError(f"{images_dir}: images have several sizes {sorted(sizes)}; one shared camera "
                         f"needs one size (split the folder by camera).")
    w, h = priors[0].width, priors[0].height
    focal = [p.focal_px for p in priors if p.focal_px]
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    prior = {"focal_px": None, "source": "none (COLMAP default 1.2 * max side)"}
    if focal:
        f = float(np.median(focal))
        cam = pycolmap.Camera.create_from_model_name(1, camera_model, f, w, h)
        reader.camera_params = ",".join(repr(float(v)) for v in cam.params)
        prior = {"focal_px": f, "source": priors[0].focal_source, "focal_mm": priors[0].focal_mm,
                 "camera": priors[0].model}
    has_gps = all(p.lat_deg is not None and p.lon_deg is not None for p in priors)
    progress(f"{len(names)} images {w}x{h}, camera {priors[0].make} {priors[0].model}; focal prior "
             f"{prior['focal_px'] and round(prior['focal_px'], 1)} px ({prior['source']}); GPS: {has_gps}")
    return priors, reader, prior, has_gps


def _extract_and_match(db: Path, images_dir: Path, names, reader, has_gps, times, progress, *,
                       max_size, max_features, matcher, exhaustive_max, threads) -> str:
    """SIFT extraction into a fresh database `db`, then matching; returns the matcher used
    ("auto" resolved: exhaustive up to `exhaustive_max` images, else spatial with GPS, else
    sequential)."""
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    if db.exists():
        db.unlink()
    ext = pycolmap.FeatureExtractionOptions()
    ext.max_image_size = int(max_size)
    ext.num_threads = int(threads)
    ext.sift.max_num_features = int(max_features)
    progress(f"SIFT extraction (max side {max_size} px, {max_features} features) ...")
    t0 = time.perf_counter()
    pycolmap.extract_features(db, images_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=ext, device=pycolmap.Device.cpu)
    times["extraction"] = time.perf_counter() - t0

    if matcher == "auto":
        matcher = "exhaustive" if len(names) <= exhaustive_max else ("spatial" if has_gps else "sequential")
    mo = pycolmap.FeatureMatchingOptions()
    mo.num_threads = int(threads)
    progress(f"{matcher} matching ...")
    t0 = time.perf_counter()
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=mo, device=pycolmap.Device.cpu)
    elif matcher == "spatial":
        if not has_gps:
            raise ValueError("--matcher spatial needs EXIF GPS in every image.")
        pycolmap.match_spatial(db, matching_options=mo, device=pycolmap.Device.cpu)
    else:
        pycolmap.match_sequential(db, matching_options=mo, device=pycolmap.Device.cpu)
    times["matching"] = time.perf_counter() - t0
    return matcher


def _map(out: Path, images_dir: Path, names, times, progress, *, threads, matcher, max_size, prior):
    """Incremental mapping into out/sparse/; the largest model is written there. Returns
    (sparse folder, the largest model's key, the COLMAP part of sfm.json)."""
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    progress("incremental mapping ...")
    t0 = time.perf_counter()
    sparse = out / "sparse"
    sparse.mkdir(exist_ok=True)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = int(threads)
    models = pycolmap.incremental_mapping(out / "database.db", images_dir, sparse, opts)
    times["mapping"] = time.perf_counter() - t0
    if not models:
        raise ValueError(f"{images_dir}: COLMAP registered no image pair (too little overlap or texture); "
                         f"try --max-size -1 or more features.")
    best_key = max(models, key=lambda k: models[k].num_reg_images())
    rec = models[best_key]
    rec.write_binary(str(sparse / str(best_key)))
    report = {"images_dir": str(images_dir), "images_total": len(names),
              "images_registered": int(rec.num_reg_images()), "num_models": len(models),
              "points": int(rec.num_points3D()), "observations": int(rec.compute_num_observations()),
              "rms_px_colmap": _rms(rec), "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
              "matcher": matcher, "max_size": max_size, "camera_prior": prior,
              "colmap_camera": {c.model.name: list(map(float, c.params)) for c in rec.cameras.values()},
              "colmap_model": str(sparse / str(best_key))}
    progress(f"COLMAP: {report['images_registered']}/{len(names)} images, {report['points']} points, "
             f"RMS {report['rms_px_colmap']:.3f} px")
    return sparse, best_key, report


def _adjust(report: dict, out: Path, model_dir: Path, names, priors, prior, has_gps, times, progress,
            *, gps_sigma, gcp, check, check_loo, gcp_sigma, calibration, calibration_mode,
            adjust_camera_model, gcp_accuracy, snooping, snooping_alpha) -> None:
    """jaxcal's self-calibrating block adjustment of the COLMAP model, its report written into
    `out`; adds the jaxcal keys to `report` (sfm.json)."""
    from .block import adjust_block, load_block, write_block_outputs

    t0 = time.perf_counter()
    positions = None
    if gps_sigma is not None and has_gps:
        positions = {"names": tuple(names), "lat": [p.lat_deg for p in priors],
                     "lon": [p.lon_deg for p in priors], "h": [p.alt_m for p in priors]}
    block = load_block(model_dir, gcp=gcp, check=check, gcp_sigma=gcp_sigma,
                       positions=positions, position_sigma=gps_sigma or (5.0, 10.0),
                       calibration=calibration, calibration_mode=calibration_mode,
                       images_total=len(names), progress=progress,
                       gcp_accuracy=gcp_accuracy)
    block.exif_prior = prior if prior["focal_px"] else None
    progress(f"jaxcal self-calibrating adjustment ({block.prep.problem.model}, "
             f"{'intrinsics held' if calibration_mode == 'fixed' else 'all intrinsics'}) ...")
    outcome = adjust_block(block, refine_intrinsics=() if calibration_mode == "fixed" else "all",
                           check_loo=check_loo, progress=progress, snooping=snooping,
                           alpha=snooping_alpha, camera_model=adjust_camera_model)
    times["jaxcal_adjust"] = time.perf_counter() - t0
    rep = write_block_outputs(block, outcome, out, title="jaxcal sfm: block report", model_dirname="model",
                              exif={"make": priors[0].make or "unknown",
                                    "model": priors[0].model or "unknown"})
    res = outcome["run"].result
    s = res.summary
    report.update({"rms_px_jaxcal": float(rep["rms_px"]), "jaxcal_summary": s.brief(),
                   "jaxcal_intrinsics": rep["intrinsics"],
                   "jaxcal_intrinsics_sigma": rep["intrinsics_sigma"],
                   "jaxcal_iterations": int(s.iterations), "jaxcal_termination": str(s.termination),
                   "datum": rep["datum"], "check_rmse_m": rep["check_rmse_m"],
                   "report": str(out / "report.md")})
    if positions is not None:
        report["georeferenced"] = {"crs": rep["crs"], "gps_sigma_m": list(gps_sigma)}
    progress(f"jaxcal: {s.brief()}")


def _param_names(model):
    from ..camera import get_model

    return get_model(model).param_names


def _rms(rec) -> float:
    from ..validate.colmap import reprojection_rms

    return float(reprojection_rms(rec)[0])
