"""`jaxcal sfm IMAGES_DIR --out DIR`: COLMAP structure from motion, then jaxcal's adjuster.

Argument parsing and printing only (progress on stdout): the pipeline, its stages and the files
it writes are `jaxcal.workflows.sfm.sfm_to_folder`.
"""

from __future__ import annotations


from pathlib import Path

from ._common import OVERWRITE_HELP, CLIError, add_control_statistics, name_list


def register(sub) -> None:
    p = sub.add_parser("sfm", help="COLMAP SfM on a folder of images, then jaxcal self-calibrating BA",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("images_dir", metavar="IMAGES_DIR", help="folder of images (JPEG with EXIF preferred)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--max-size", type=int, default=1600, metavar="PX",
                   help="longest image side used for SIFT (default 1600; -1 = full size)")
    p.add_argument("--max-features", type=int, default=4096, metavar="N", help="SIFT features per image (default 4096)")
    p.add_argument("--camera-model", default="SIMPLE_RADIAL", metavar="auto|MODEL",
                   help="COLMAP camera model for the shared camera (default SIMPLE_RADIAL); auto: "
                        "SfM with SIMPLE_RADIAL, then the adjustment tests the additional "
                        "parameters and uses the smallest sufficient model")
    p.add_argument("--matcher", choices=("auto", "exhaustive", "spatial", "sequential"), default="auto",
                   help="pair selection (default auto: exhaustive for small sets, spatial with GPS)")
    p.add_argument("--exhaustive-max", type=int, default=40, metavar="N",
                   help="auto matcher: exhaustive up to N images (default 40)")
    p.add_argument("--threads", type=int, default=-1, metavar="N", help="threads for pycolmap (default all)")
    p.add_argument("--no-adjust", action="store_true", help="stop after COLMAP's mapping")
    p.add_argument("--gps-sigma", type=float, nargs=2, default=(5.0, 10.0), metavar=("XY", "Z"),
                   help="EXIF GPS camera-position prior sigmas in m (default 5 10); the adjusted "
                        "model is then in a local east-north-up frame (metres)")
    p.add_argument("--no-gps", action="store_true", help="ignore EXIF GPS in the adjustment (free network)")
    p.add_argument("--gcp", metavar="FILE", help="GCP / check-point file (ODM gcp_list.txt, jaxcal text, "
                   "OpenSfM JSON, Metashape markers XML)")
    p.add_argument("--check", metavar="NAMES", default="", type=name_list, help="comma-separated GCP names used only as check points")
    p.add_argument("--check-loo", action="store_true", help="leave-one-out: each GCP in turn a check point")
    p.add_argument("--gcp-sigma", type=float, nargs=2, metavar=("XY", "Z"), help="GCP sigmas in m (replace the file's)")
    p.add_argument("--calibration", metavar="calib.json", help="a pre-calibration (jaxcal calibration.json)")
    p.add_argument("--calibration-mode", choices=("fixed", "prior"), help="hold the pre-calibration or use it as a prior")
    add_control_statistics(p, camera_model=False)
    p.add_argument("--verbose", action="store_true", help="show COLMAP's log")
    p.set_defaults(func=run)


def _progress(msg: str) -> None:
    print(f"[sfm] {msg}", flush=True)  # stdout: stderr is for a failure's one line


def run(args) -> int:
    if (args.calibration is None) != (args.calibration_mode is None):
        raise CLIError("--calibration and --calibration-mode fixed|prior go together; give both or neither.")
    if (args.check or args.check_loo or args.gcp_sigma) and not args.gcp:
        raise CLIError("--check, --check-loo and --gcp-sigma need --gcp FILE.")
    _check_numbers(args)
    from ..workflows.sfm import sfm_to_folder

    try:
        report = sfm_to_folder(
            args.images_dir, args.out, overwrite=args.overwrite, max_size=args.max_size,
            max_features=args.max_features, camera_model=args.camera_model,
            gcp_accuracy=args.gcp_accuracy, snooping=not args.no_snooping,
            snooping_alpha=args.snooping_alpha, matcher=args.matcher,
            exhaustive_max=args.exhaustive_max, threads=args.threads, adjust=not args.no_adjust,
            gps_sigma=None if args.no_gps else tuple(args.gps_sigma), gcp=args.gcp,
            check=args.check, check_loo=args.check_loo, gcp_sigma=args.gcp_sigma,
            calibration=args.calibration, calibration_mode=args.calibration_mode,
            verbose=args.verbose, progress=_progress)
    except ValueError as e:
        raise CLIError(str(e)) from None
    out = Path(args.out)
    print(f"sfm: {report['images_registered']}/{report['images_total']} images, {report['points']} points, "
          f"RMS {report['rms_px_colmap']:.3f} px (COLMAP)"
          + (f" -> {report['rms_px_jaxcal']:.3f} px (jaxcal)" if "rms_px_jaxcal" in report else "")
          + f", {report['time_s']['total']:.1f} s -> {out}")
    return 0


def _check_numbers(args) -> None:
    if args.max_size == 0 or args.max_size < -1:
        raise CLIError(f"--max-size must be a positive number of pixels or -1 (full size), got {args.max_size}.")
    for flag, v in (("--max-features", args.max_features), ("--exhaustive-max", args.exhaustive_max)):
        if v < 1:
            raise CLIError(f"{flag} must be a positive integer, got {v}.")
    if args.threads == 0 or args.threads < -1:
        raise CLIError(f"--threads must be positive or -1 (all cores), got {args.threads}.")
    for flag, pair in (("--gps-sigma", args.gps_sigma), ("--gcp-sigma", args.gcp_sigma)):
        if pair is not None and not all(v > 0 and v != float("inf") for v in pair):
            raise CLIError(f"{flag} XY Z must be positive numbers of metres, got {' '.join(map(str, pair))}.")
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    known = [n for n in pycolmap.CameraModelId.__members__ if n != "INVALID"]
    if args.camera_model not in known + ["auto"]:
        raise CLIError(f"--camera-model {args.camera_model!r} is not a COLMAP camera model; use one of "
                       f"{', '.join(known)}.")
