"""`jaxcal plan-calibration --camera 640x480 --focal-px 600 --target chessboard:9x6:0.025
--distance 0.4:0.8 --out DIR`: predicted intrinsic sigmas and correlations for a planned set of
board poses, the next-best pose, a sensor-coverage map and the board size the field of view and
working distance call for (plan.json, report.md, coverage.png)."""

from __future__ import annotations


def register(sub) -> None:
    from ._common import OVERWRITE_HELP, defaults_formatter

    p = sub.add_parser("plan-calibration", help="predict how well planned board poses calibrate a camera",
                       description="Predict the posterior sigmas and correlations of the intrinsics for a "
                                   "planned calibration session (the calibration adjustment's covariance at "
                                   "the planned poses, noise-free), the next-best pose from a candidate set, "
                                   "a sensor-coverage map and the recommended board size (20-60 % of the "
                                   "image). Default poses: centre, corners and edges of the frame, near and "
                                   "far, tilted 30-40 degrees about both axes.",
                       formatter_class=defaults_formatter())
    p.add_argument("--camera", required=True, metavar="WxH", help="image size in px, e.g. 1920x1080")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--focal-px", type=float, default=None, metavar="F", help="focal length in px")
    g.add_argument("--fov-deg", type=float, default=None, metavar="D", help="horizontal field of view (deg)")
    p.add_argument("--model", default="OPENCV", help="camera model (jaxcal models)")
    p.add_argument("--target", default=None, metavar="SPEC",
                   help="chessboard:9x6:0.025 (inner corners, square m), circles:4x11:0.02, "
                        "charuco:5x7:0.04:0.03[:DICT] (squares, square m, marker m) or the board.json "
                        "that `jaxcal target` writes; or give calibrate's --pattern options instead")
    p.add_argument("--pattern", choices=("chessboard", "charuco", "circles", "acircles"), default=None,
                   help="as calibrate --pattern (with --inner-corners or --squares, --square in m, "
                        "--marker, --dictionary), instead of --target")
    p.add_argument("--inner-corners", default=None, metavar="COLSxROWS", help="as calibrate")
    p.add_argument("--squares", default=None, metavar="COLSxROWS", help="ChArUco squares, as calibrate")
    p.add_argument("--square", type=float, default=None, help="square side / circle spacing (m), as calibrate")
    p.add_argument("--marker", type=float, default=None, help="ChArUco marker side (m)")
    p.add_argument("--dictionary", default="DICT_6X6_250", help="ArUco dictionary (ChArUco)")
    p.add_argument("--distance", required=True, metavar="NEAR[:FAR]", help="working distance(s) in m")
    p.add_argument("--poses", default=None, metavar="CSV",
                   help="planned poses instead of the default pattern: header label,u_px,v_px,"
                        "distance_m,tilt_x_deg,tilt_y_deg[,roll_deg]")
    p.add_argument("--noise-px", type=float, default=0.2, help="corner noise (px, 1 sigma)")
    p.add_argument("--fix", default="", help="comma-separated parameters held (as calibrate --fix)")
    p.add_argument("--objective", default="image_rms",
                   help="next-best-pose objective: image_rms (RMS pixel uncertainty over the frame) "
                        "or sigma:NAME (e.g. sigma:k1)")
    p.add_argument("--montecarlo", type=int, default=0, metavar="N",
                   help="also simulate N noisy calibrations of the plan and compare their spread")
    p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..calib.checkerboard import parse_size
    from ..design.calibration_plan import plan_calibration
    from ._common import CLIError, output_folder

    try:
        width, height = parse_size(args.camera, "--camera")
        parts = args.distance.split(":")
        try:
            dist = tuple(float(x) for x in parts)
        except ValueError:
            dist = ()
        if len(dist) not in (1, 2):
            raise ValueError(f"--distance must be NEAR[:FAR] in metres (e.g. 0.5:1.5), got {args.distance!r}.")
        near, far = (dist[0], dist[0]) if len(dist) == 1 else dist
        if args.montecarlo < 0 or args.montecarlo == 1:
            raise ValueError(f"--montecarlo N must be 0 (off) or >= 2 trials, got {args.montecarlo}.")
        fix = tuple(s.strip() for s in args.fix.split(",") if s.strip())
        target = _target(args)
    except ValueError as e:
        raise CLIError(str(e)) from None
    folder = output_folder(args.out, args.overwrite)
    try:
        r = plan_calibration(width=width, height=height, focal_px=args.focal_px, fov_deg=args.fov_deg,
                             model=args.model, target=target, distance=(near, far),
                             poses_csv=args.poses, noise_px=args.noise_px, fix=fix,
                             objective=args.objective, montecarlo=args.montecarlo, seed=args.seed,
                             out=folder.out, overwrite=args.overwrite)
    except ValueError as e:
        raise CLIError(str(e)) from None
    pred = r["predicted"]
    print(f"{len(r['poses'])} planned poses, {r['target']['description']}, noise {r['noise_px']:g} px")
    print("predicted sigma: " + ", ".join(f"{n} {s:.3g}" for n, s in zip(pred["names"], pred["sigma"])))
    if "montecarlo" in r:
        mc = r["montecarlo"]
        print(f"Monte Carlo ({mc['trials']} trials) / predicted: "
              + ", ".join(f"{n} {q:.2f}" for n, q in zip(mc["names"], mc["ratio_to_predicted"])))
    nb = r["next_best"]
    print(f"{r['objective']['name']} {r['objective']['value']:.4g}; next best pose {nb['label']}: "
          f"-{nb['reduction_pct']:.1f} %")
    for n in r["board_recommendation"]["notes"]:
        print(f"board: {n}")
    print(f"wrote {folder.out}/ (plan.json, report.md, coverage.png)")
    return 0


def _target(args):
    """--target SPEC, or a Board from calibrate's --pattern options (ValueError if neither or both)."""
    from ..calib import board_from_options

    if (args.target is None) == (args.pattern is None):
        raise ValueError("give --target SPEC (e.g. chessboard:9x6:0.025) or calibrate's --pattern options "
                         "(--pattern chessboard --inner-corners 9x6 --square 0.025), one of the two.")
    if args.target is not None:
        return args.target
    if args.square is None:
        raise ValueError(f"--pattern {args.pattern} needs --square (m).")
    return board_from_options(args.pattern, inner_corners=args.inner_corners, squares=args.squares,
                              square=args.square, marker=args.marker, dictionary=args.dictionary)
