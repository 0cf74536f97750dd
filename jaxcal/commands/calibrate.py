"""`jaxcal calibrate IMAGES... --pattern chessboard --inner-corners 9x6 --square 0.025 --out DIR`:
planar-target calibration (detection, Zhang + PnP, refinement by the jaxcal adjuster,
validation) writing calibration.json, OpenCV/ROS YAML, COLMAP and Metashape files, images,
plots and report.md into DIR."""

from __future__ import annotations

import glob
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="calibrate a camera from images of a chessboard, ChArUco "
                                         "board or circle grid")
    p.add_argument("images", nargs="+", metavar="IMAGES", help="image files (globs are expanded)")
    p.add_argument("--pattern", choices=("chessboard", "charuco", "circles", "acircles"),
                   default="chessboard")
    p.add_argument("--inner-corners", default=None, metavar="COLSxROWS",
                   help="chessboard inner corners (OpenCV patternSize, e.g. 9x6) or circle-grid size")
    p.add_argument("--squares", default=None, metavar="COLSxROWS",
                   help="ChArUco squares (e.g. 5x7); alternative to --inner-corners (= squares - 1)")
    p.add_argument("--square", type=float, default=0.025, help="square side / circle spacing (m)")
    p.add_argument("--marker", type=float, default=None, help="ChArUco marker side (m)")
    p.add_argument("--dictionary", default="DICT_6X6_250", help="ArUco dictionary (ChArUco)")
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
    p.add_argument("--holdout", type=int, default=0, metavar="K", help="K-fold hold-out validation")
    p.add_argument("--engine", choices=("auto", "ba", "dense"), default="auto",
                   help="refinement: jaxcal.ba.solve (ba), the calib module's dense LM, or auto")
    p.add_argument("--scale-to", default=None, metavar="WxH",
                   help="also write calibration_WxH.json for another resolution of the same sensor")
    p.add_argument("--no-images", action="store_true", help="skip Corners/, Poses/, Undistorted/")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.set_defaults(func=run)


def _expand(images) -> list[Path]:
    out = []
    for s in images:
        hits = sorted(glob.glob(s)) if any(c in s for c in "*?[") else [s]
        out += [Path(h) for h in hits]
    return out


def run(args) -> int:
    from ..calib import Board, calibrate_checkerboard, parse_size
    from ..calib.outputs import write_outputs
    from ._common import CLIError, prepare_out_dir

    paths = _expand(args.images)
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise CLIError(f"image(s) not found: {', '.join(missing[:5])}")
    try:
        if args.pattern == "charuco":
            if args.squares:
                sx, sy = parse_size(args.squares, "--squares")
                cols, rows = sx - 1, sy - 1
            elif args.inner_corners:
                cols, rows = parse_size(args.inner_corners)
            else:
                raise ValueError("--pattern charuco needs --squares COLSxROWS (or --inner-corners).")
        else:
            if not args.inner_corners:
                raise ValueError(f"--pattern {args.pattern} needs --inner-corners COLSxROWS (e.g. 9x6).")
            cols, rows = parse_size(args.inner_corners)
        board = Board(args.pattern, cols, rows, args.square, args.marker,
                      args.dictionary if args.pattern == "charuco" else None)
        sensor = None
        if args.sensor_size:
            sensor = tuple(float(x) for x in args.sensor_size.lower().split("x"))
            if len(sensor) != 2 or min(sensor) <= 0:
                raise ValueError(f"--sensor-size must be WxH in mm, got {args.sensor_size!r}.")
        scale_to = parse_size(args.scale_to, "--scale-to") if args.scale_to else None
        model = args.model or ("OPENCV_FISHEYE" if args.fisheye else "OPENCV")
        from ..camera import get_model

        m = get_model(model)
        fix = tuple(s.strip() for s in args.fix.split(",") if s.strip())
        for name in fix:
            m.index(name)
    except ValueError as e:
        raise CLIError(str(e)) from None
    out = prepare_out_dir(args.out, args.overwrite)
    print(f"calibrating {len(paths)} images: {board.describe()}, model {m.name}"
          + (f", fixed {','.join(fix)}" if fix else ""))
    try:
        result, dets = calibrate_checkerboard(paths, board, model=m.name, fix=fix, engine=args.engine,
                                              detector=args.detector,
                                              reject_outliers=args.reject_outliers,
                                              holdout=args.holdout, log=print)
    except ValueError as e:
        raise CLIError(str(e)) from None
    write_outputs(result, out, dets, paths, sensor_size_mm=sensor, images=not args.no_images,
                  scale_to=scale_to)
    print(f"{m.name}: " + ", ".join(f"{n} {v:.6g} +- {s:.2g}" for n, v, s in
                                     zip(m.param_names, result.params, result.sigma)))
    print(f"RMS {result.rms_px:.4f} px over {len(result.used_views())} views "
          f"({result.engine}, {result.iterations} iterations, {result.termination}); wrote {out}/")
    return 0
