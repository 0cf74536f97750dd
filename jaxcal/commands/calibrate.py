"""`jaxcal calibrate IMAGES... --pattern chessboard --inner-corners 9x6 --square 0.025 --out DIR`:
planar-target calibration (detection, Zhang + PnP, refinement by the jaxcal adjuster,
validation) writing calibration.json, OpenCV/ROS YAML, COLMAP and Metashape files, images,
plots and report.md into DIR."""

from __future__ import annotations

import glob
from pathlib import Path


def register(sub) -> None:

    from ._common import OVERWRITE_HELP, add_board_options, defaults_formatter

    p = sub.add_parser("calibrate", help="calibrate a camera from images of a chessboard, ChArUco "
                                         "board or circle grid",
                       description="Planar-target calibration: detection, Zhang + PnP, refinement by "
                                   "the jaxcal adjuster, validation. Writes calibration.json, "
                                   "OpenCV/ROS YAML, COLMAP and Metashape files, images, plots and "
                                   "report.md into --out. Unreadable files and images without the "
                                   "target are skipped and listed.",
                       formatter_class=defaults_formatter())
    p.add_argument("images", nargs="*", metavar="IMAGES",
                   help="image files, folders of images, or globs (quoted globs are expanded); "
                        "or none, with --corners")
    p.add_argument("--corners", default=None, metavar="FILE",
                   help="calibrate from corners detected elsewhere instead of images: .npz "
                        "(object_points views x points x 3, image_points views x points x 2, "
                        "image_size w h) or OpenCV FileStorage .xml/.yml (objectPoints, "
                        "imagePoints, imageSize)")
    add_board_options(p)
    p.add_argument("--model", default=None,
                   help="camera model (jaxcal models); default OPENCV, OPENCV_FISHEYE with --fisheye")
    p.add_argument("--fisheye", action="store_true", help="wide lens: default model OPENCV_FISHEYE")
    p.add_argument("--fix", default="", help="comma-separated parameters held at their initial value "
                                             "(distortion: 0), e.g. k3 or p1,p2")
    p.add_argument("--sensor-size", default=None, metavar="WxH",
                   help="sensor size in mm (e.g. 6.17x4.55): focal length in mm too")
    p.add_argument("--detector", choices=("classic", "sb"), default="classic",
                   help="chessboard detector: findChessboardCorners + cornerSubPix (classic) or "
                        "findChessboardCornersSB")
    p.add_argument("--reject-outliers", action="store_true",
                   help="drop views with RMS > 2x the median and recalibrate")
    p.add_argument("--holdout", type=int, default=0, metavar="K", help="K-fold hold-out validation (0: none)", )
    p.add_argument("--engine", choices=("auto", "ba", "dense"), default="auto",
                   help="refinement: jaxcal.ba.solve (ba), the calib module's dense LM, or auto")
    p.add_argument("--scale-to", default=None, metavar="WxH",
                   help="also write calibration_WxH.json for another resolution of the same sensor")
    p.add_argument("--no-images", action="store_true", help="skip Corners/, Poses/, Undistorted/")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


IMAGE_EXT = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


def _expand(images) -> list[Path]:
    """Files as given, folders as their image files, globs expanded; CLIError for a glob or
    folder that yields nothing (and for a missing file)."""
    from ._common import CLIError

    out = []
    for s in images:
        if any(c in s for c in "*?["):
            hits = sorted(glob.glob(s))
            if not hits:
                raise CLIError(f"IMAGES {s!r} matches no file; check the pattern (quote it so the shell "
                               f"does not expand it first).")
            out += [Path(h) for h in hits if not Path(h).is_dir()]
        elif Path(s).is_dir():
            hits = sorted(p for p in Path(s).iterdir() if p.suffix.lower() in IMAGE_EXT)
            if not hits:
                raise CLIError(f"IMAGES folder {s} holds no image ({', '.join(IMAGE_EXT)}).")
            out += hits
        else:
            out.append(Path(s))
    return out


def _positive(value, flag: str, unit: str):
    import math

    from ._common import CLIError

    if value is not None and not (math.isfinite(value) and value > 0):
        raise CLIError(f"{flag} must be a positive length in {unit}, got {value:g}.")


def _fix_names(args, model) -> tuple[str, ...]:
    """--fix as a tuple of parameter names of `model`; ValueError naming --fix if one is unknown."""
    fix = tuple(s.strip() for s in args.fix.split(",") if s.strip())
    for name in fix:
        try:
            model.index(name)
        except ValueError as e:
            raise ValueError(f"--fix: {e}") from None
    return fix


def _sensor_and_scale(args):
    """(--sensor-size as (w, h) mm or None, --scale-to as (w, h) px or None); ValueError if bad."""
    from ..calib.checkerboard import parse_size

    sensor = None
    if args.sensor_size:
        try:
            sensor = tuple(float(x) for x in args.sensor_size.lower().split("x"))
        except ValueError:
            sensor = ()
        if len(sensor) != 2 or not min(sensor) > 0:
            raise ValueError(f"--sensor-size must be WxH in mm, got {args.sensor_size!r}.")
    scale_to = parse_size(args.scale_to, "--scale-to") if args.scale_to else None
    return sensor, scale_to


def run(args) -> int:
    from ..calib import board_from_options, calibrate_checkerboard
    from ..calib.outputs import write_outputs
    from ..workflows.calibrate import calibration_model
    from ._common import CLIError, output_folder

    if args.corners is not None:
        return _run_corners(args)
    if not args.images:
        raise CLIError("give IMAGES (files, folders or globs) or --corners FILE.")
    paths = _expand(args.images)
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise CLIError(f"image(s) not found: {', '.join(missing[:5])}")
    _positive(args.square, "--square", "metres")
    _positive(args.marker, "--marker", "metres")
    if args.holdout < 0 or args.holdout == 1:
        raise CLIError(f"--holdout K must be 0 (none) or >= 2 folds, got {args.holdout}.")
    try:
        board = board_from_options(args.pattern, inner_corners=args.inner_corners,
                                   squares=args.squares, square=args.square, marker=args.marker,
                                   dictionary=args.dictionary)
        sensor, scale_to = _sensor_and_scale(args)
        m = calibration_model(args.model, fisheye=args.fisheye)
        fix = _fix_names(args, m)
    except ValueError as e:
        raise CLIError(str(e)) from None
    folder = output_folder(args.out, args.overwrite)
    out = folder.out
    unreadable = []

    def log(msg: str) -> None:
        if "cannot read the image" in msg:  # stdout: stderr carries only a failure's one line
            unreadable.append(msg.split(":")[0])
            msg = f"warning: {msg}"
        print(msg, flush=True)

    print(f"calibrating {len(paths)} images: {board.describe()}, model {m.name}"
          + (f", fixed {','.join(fix)}" if fix else ""))
    try:
        result, dets = calibrate_checkerboard(paths, board, model=m.name, fix=fix, engine=args.engine,
                                              detector=args.detector,
                                              reject_outliers=args.reject_outliers,
                                              holdout=args.holdout, log=log)
        with folder as tmp:
            write_outputs(result, tmp, dets, paths, sensor_size_mm=sensor, images=not args.no_images,
                          scale_to=scale_to)
    except ValueError as e:
        raise CLIError(str(e)) from None
    if unreadable:
        print(f"skipped {len(unreadable)} unreadable file(s): {', '.join(unreadable)}")
    print(f"{m.name}: " + ", ".join(f"{n} {v:.6g} +- {s:.2g}" for n, v, s in
                                     zip(m.param_names, result.params, result.sigma)))
    print(f"RMS {result.rms_px:.4f} px over {len(result.used_views())} views "
          f"({result.engine}, {result.iterations} iterations, {result.termination}); wrote {out}/")
    return 0


def _run_corners(args) -> int:
    """`calibrate --corners FILE`: the same calibration and outputs, from a corners file."""
    from ..calib.corners_io import calibrate_corners, read_corners
    from ..calib.outputs import write_outputs
    from ..workflows.calibrate import calibration_model
    from ._common import CLIError, output_folder

    if args.images:
        raise CLIError(f"give IMAGES or --corners FILE, not both (got {len(args.images)} image "
                       f"argument(s) and --corners {args.corners}).")
    if args.holdout < 0 or args.holdout == 1:
        raise CLIError(f"--holdout K must be 0 (none) or >= 2 folds, got {args.holdout}.")
    try:
        m = calibration_model(args.model, fisheye=args.fisheye)
        fix = _fix_names(args, m)
        sensor, scale_to = _sensor_and_scale(args)
        corners = read_corners(args.corners)  # a malformed file fails here, before any work
    except ValueError as e:
        raise CLIError(str(e)) from None
    folder = output_folder(args.out, args.overwrite)
    n_pts = sum(len(v.pixels) for v in corners.views)
    print(f"calibrating from {args.corners}: {len(corners.views)} views, {n_pts} corners, "
          f"{corners.width}x{corners.height} px, model {m.name}" + (f", fixed {','.join(fix)}" if fix else ""),
          flush=True)
    try:
        result, _ = calibrate_corners(corners, model=m.name, fix=fix, engine=args.engine,
                                      reject_outliers=args.reject_outliers, holdout=args.holdout,
                                      log=lambda msg: print(msg, flush=True))
        with folder as tmp:
            write_outputs(result, tmp, sensor_size_mm=sensor, images=False, scale_to=scale_to)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(f"{m.name}: " + ", ".join(f"{n} {v:.6g} +- {s:.2g}" for n, v, s in
                                     zip(m.param_names, result.params, result.sigma)))
    print(f"RMS {result.rms_px:.4f} px over {len(result.used_views())} views "
          f"({result.engine}, {result.iterations} iterations, {result.termination}); wrote {folder.out}/")
    return 0
