"""`jaxcal calibrate-rig --camera left 'DIR/left*.jpg' --camera right 'DIR/right*.jpg' --pattern
chessboard --inner-corners 9x6 --square 0.025 --out DIR`: stereo / multi-camera rig calibration
(mono calibrations, then one joint adjustment of intrinsics and extrinsics) writing rig.json,
stereo_opencv.yml, camera_info_<name>.yaml, camchain.yaml, colmap_rig_config.json, report.md,
epipolar_histogram.png and Rectified/ into DIR."""

from __future__ import annotations

import glob
from pathlib import Path

IMAGE_EXT = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


def register(sub) -> None:
    from ._common import OVERWRITE_HELP, add_board_options, defaults_formatter

    p = sub.add_parser("calibrate-rig", help="calibrate a stereo pair or multi-camera rig from "
                                             "images of a board",
                       description="Rig calibration: per camera a mono calibration (initial "
                                   "intrinsics and board poses), initial extrinsics from the median "
                                   "relative pose over shared frames, then one joint adjustment. "
                                   "Frames are paired by sorted file name order (image i of every "
                                   "camera is frame i) or by --pairs. The first camera is the rig "
                                   "reference.",
                       formatter_class=defaults_formatter())
    p.add_argument("--camera", nargs=2, action="append", metavar=("NAME", "IMAGES"), required=True,
                   help="a camera's name and its images (a quoted glob, a folder or one file); "
                        "repeat for every camera, the reference first")
    add_board_options(p)
    p.add_argument("--model", default="OPENCV", help="camera model of every camera (jaxcal models)")
    p.add_argument("--fix", default="", help="comma-separated parameters held at their initial value "
                                             "in every camera (distortion: 0), e.g. k3")
    p.add_argument("--fix-intrinsics", action="store_true",
                   help="hold the mono-calibrated intrinsics in the joint adjustment "
                        "(cv2.CALIB_FIX_INTRINSIC)")
    p.add_argument("--pairs", default=None, metavar="FILE",
                   help="CSV pairing images into frames: a header of camera names, one row of "
                        "image file names per frame (empty: not in that frame)")
    p.add_argument("--detector", choices=("classic", "sb"), default="classic",
                   help="chessboard detector")
    p.add_argument("--engine", choices=("auto", "ba", "dense"), default="auto",
                   help="the mono calibrations' refinement engine")
    p.add_argument("--holdout", type=int, default=0, metavar="N",
                   help="leave N frames (seen by >= 2 cameras, evenly spaced) out of the joint adjustment "
                        "and report the epipolar error and ranging on them")
    p.add_argument("--no-images", action="store_true", help="skip Rectified/")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def _expand(name: str, spec: str) -> list[Path]:
    from ._common import CLIError

    if any(c in spec for c in "*?["):
        hits = sorted(Path(h) for h in glob.glob(spec) if not Path(h).is_dir())
        if not hits:
            raise CLIError(f"--camera {name} {spec!r} matches no file; check the pattern (quote it so "
                           f"the shell does not expand it first).")
        return hits
    p = Path(spec)
    if p.is_dir():
        hits = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_EXT)
        if not hits:
            raise CLIError(f"--camera {name}: folder {spec} holds no image ({', '.join(IMAGE_EXT)}).")
        return hits
    if not p.is_file():
        raise CLIError(f"--camera {name}: image {spec} not found.")
    return [p]


def _board(args):
    import math

    from ..calib import board_from_options

    for flag, v in (("--square", args.square), ("--marker", args.marker)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{flag} must be a positive length in metres, got {v:g}.")
    return board_from_options(args.pattern, inner_corners=args.inner_corners, squares=args.squares,
                              square=args.square, marker=args.marker, dictionary=args.dictionary)


def run(args) -> int:
    from ..camera import get_model
    from ..rig.calibrate import calibrate_rig
    from ..rig.outputs import write_rig_outputs
    from ._common import CLIError, output_folder

    names = [n for n, _ in args.camera]
    if len(names) < 2:
        raise CLIError(f"a rig needs at least 2 --camera NAME IMAGES, got {len(names)}.")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CLIError(f"--camera names must be distinct; {dup[0]!r} is given twice.")
    cameras = {n: _expand(n, spec) for n, spec in args.camera}
    if args.pairs is not None and not Path(args.pairs).is_file():
        raise CLIError(f"--pairs {args.pairs}: no such file.")
    try:
        board = _board(args)
        m = get_model(args.model)
        fix = tuple(s.strip() for s in args.fix.split(",") if s.strip())
        for n in fix:
            try:
                m.index(n)
            except ValueError as e:
                raise ValueError(f"--fix: {e}") from None
    except ValueError as e:
        raise CLIError(str(e)) from None
    folder = output_folder(args.out, args.overwrite)
    print(f"calibrating a rig of {len(names)} cameras ({', '.join(f'{n}: {len(p)} images' for n, p in cameras.items())}): "
          f"{board.describe()}, model {m.name}", flush=True)
    try:
        rc = calibrate_rig(cameras, board, model=m.name, fix_intrinsics=args.fix_intrinsics, fix=fix,
                           pairs=args.pairs, engine=args.engine, detector=args.detector,
                           holdout=args.holdout, log=lambda s: print(s, flush=True))
        with folder as tmp:
            write_rig_outputs(rc, tmp, None if args.no_images else cameras)
    except ValueError as e:
        raise CLIError(str(e)) from None
    for k in rc.skipped_frames:
        print(f"skipped for the extrinsics: frame {k['frame']} ({', '.join(k['images'].values())}): {k['reason']}")
    if rc.holdout:
        h = rc.holdout
        print(f"hold-out frames {h['frames']}: epipolar RMS {h['epipolar_rms_px']:.4f} px (adjusted frames "
              f"{h['epipolar_rms_px_adjusted_frames']:.4f} px)")
    print(f"RMS {rc.rms_px:.4f} px, epipolar RMS {rc.epipolar_rms_px:.4f} px, baseline "
          f"{rc.baseline_m:.6f} m over {len(rc.frames_used)} frames; wrote {folder.out}/")
    return 0
