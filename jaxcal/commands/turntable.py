"""`jaxcal turntable --corners corners.npz --calibration calib.json [--angles angles.csv] --out DIR`:
the rotation axis of a turntable (rotary stage) relative to a camera, by one constrained bundle
adjustment of the board corners at every position, with Niu et al.'s circle fit + PCA as the
baseline. Writes DIR/axis.json, DIR/report.md, DIR/turntable.png.
Argument parsing and printing only: the computation is `jaxcal.turntable.outputs.write_turntable`.
"""

from __future__ import annotations

from ._common import OVERWRITE_HELP, CLIError, defaults_formatter, output_folder


def register(sub) -> None:
    p = sub.add_parser(
        "turntable",
        help="rotation axis of a turntable / rotary stage relative to a camera (constrained BA)",
        description=__doc__.split("\n\n")[0], formatter_class=defaults_formatter(),
    )
    p.add_argument("--corners", required=True, metavar="FILE",
                   help="corners of the board at each stage position, in order: .npz "
                        "(object_points, image_points, image_size[, image_names]) or OpenCV "
                        "FileStorage, as for calibrate --corners")
    p.add_argument("--calibration", required=True, metavar="JSON",
                   help="the camera's calibration.json (held fixed unless --refine-intrinsics)")
    p.add_argument("--angles", default=None, metavar="CSV",
                   help="encoder angles: CSV with columns image,angle_deg (priors on the stage "
                        "angles); without it the angles are unknowns")
    p.add_argument("--angle-sigma-deg", type=float, default=0.01,
                   help="standard deviation of an encoder angle (deg)")
    p.add_argument("--sigma-px", type=float, default=0.2,
                   help="a-priori corner standard deviation (px); sigmas are scaled a posteriori")
    p.add_argument("--refine-intrinsics", action="store_true",
                   help="adjust the intrinsics that have a sigma in the calibration too")
    p.add_argument("--min-span-deg", type=float, default=30.0,
                   help="refuse positions spanning less of the circle (deg)")
    p.add_argument("--bridge", nargs=3, default=None, metavar=("WATCHER_LARGE", "MOUNTED_LARGE", "MOUNTED_CALIB"),
                   help="Niu et al.'s set-up: the axis relative to a camera that turns with the stage; "
                        "corners files of a large static board: one view by the watching camera at "
                        "position 0, and the mounted camera's view at position 0 or its views at several "
                        "positions (image_names = the positions' names); the mounted camera's "
                        "calibration.json (same model)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..ba import SolveError
    from ..turntable.outputs import write_turntable

    for name, v in (("--angle-sigma-deg", args.angle_sigma_deg), ("--sigma-px", args.sigma_px)):
        if not v > 0:
            raise CLIError(f"{name} must be positive, got {v}.")
    folder = output_folder(args.out, args.overwrite)  # refuse early; nothing is left when an input is bad
    out = folder.out
    try:
        with folder as tmp:
            r = write_turntable(tmp, args.corners, args.calibration, args.angles,
                                angle_sigma_deg=args.angle_sigma_deg, sigma_px=args.sigma_px,
                                refine_intrinsics=args.refine_intrinsics,
                                min_span_deg=args.min_span_deg, bridge=args.bridge)
    except (ValueError, SolveError) as e:  # one line naming the file / position and how to fix
        raise CLIError(str(e).splitlines()[0]) from None
    d = r.direction
    print(f"axis direction {d[0]:.6f} {d[1]:.6f} {d[2]:.6f} (sigma {r.sigma_direction_deg:.4f} deg), "
          f"point {r.point_m[0]:.5f} {r.point_m[1]:.5f} {r.point_m[2]:.5f} m; "
          f"{r.angle_to_optical_axis_deg:.4f} deg to the optical axis; rms {r.rms_px:.3f} px")
    print(f"circle fit + PCA baseline: {r.baseline_angle_to_adjusted_deg:.4f} deg from the adjusted axis")
    if r.mounted:
        m = r.mounted
        print(f"mounted camera: {m['angle_to_optical_axis_deg']:.4f} +- {m['sigma_angle_to_optical_axis_deg']:.4f} deg "
              f"between the axis and its optical axis (sigma of the direction {m['sigma_direction_deg']:.4f} deg)")
    for w in r.warnings:
        print(f"warning: {w}")
    print(f"wrote {out / 'axis.json'}, {out / 'report.md'}, {out / 'turntable.png'}")
    return 0
