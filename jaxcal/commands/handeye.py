"""`jaxcal handeye --robot-poses poses.csv --corners corners.npz --calibration calib.json --out DIR`:
hand-eye calibration as one bundle adjustment.

Robot poses (base_from_gripper, metres: columns image,qw,qx,qy,qz,tx,ty,tz) and board corners
per image (`calibrate --corners` format with image_names) with the camera's calibration ->
X (gripper_from_camera; base_from_camera with --eye-to-hand) and the board pose
(base_from_board; gripper_from_board with --eye-to-hand), started from the best of OpenCV's
five closed forms. Writes DIR/handeye.json, DIR/report.md, DIR/residuals.png. The computation
is `jaxcal.handeye.run_handeye`.
"""

from __future__ import annotations

from ._common import OVERWRITE_HELP, CLIError, defaults_formatter, output_folder


def register(sub) -> None:
    p = sub.add_parser("handeye", help="hand-eye calibration (eye in hand / eye to hand) as one adjustment",
                       description=__doc__.split("\n\n")[0], formatter_class=defaults_formatter())
    p.add_argument("--robot-poses", required=True, metavar="CSV",
                   help="image,qw,qx,qy,qz,tx,ty,tz: base_from_gripper per image, metres")
    p.add_argument("--corners", required=True, metavar="FILE",
                   help="corners .npz (object_points, image_points, image_size, image_names) or FileStorage")
    p.add_argument("--calibration", required=True, metavar="JSON", help="the camera's calibration.json")
    p.add_argument("--eye-to-hand", action="store_true",
                   help="camera fixed in the base, board on the gripper")
    p.add_argument("--refine-intrinsics", action="store_true",
                   help="adjust the intrinsics too (those with sigma > 0 in the calibration)")
    p.add_argument("--robot-sigma", nargs=2, type=float, default=(0.01, 1e-4), metavar=("DEG", "M"),
                   help="robot pose standard deviation: rotation (deg) and translation (m)")
    p.add_argument("--corner-sigma", type=float, default=None, metavar="PX",
                   help="corner standard deviation (px); default: estimated by per-view resection")
    p.add_argument("--reject-outliers", action="store_true",
                   help="re-solve once without the loop rows of flagged stations")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..handeye import run_handeye

    deg, m = args.robot_sigma
    if not (deg > 0 and m > 0):
        raise CLIError(f"--robot-sigma {deg:g} {m:g}: both must be positive (rotation deg, translation m).")
    if args.corner_sigma is not None and not args.corner_sigma > 0:
        raise CLIError(f"--corner-sigma {args.corner_sigma:g}: must be positive (px).")
    folder = output_folder(args.out, args.overwrite)
    try:
        with folder as tmp:
            r = run_handeye(tmp, args.robot_poses, args.corners, args.calibration,
                            eye_to_hand=args.eye_to_hand, refine_intrinsics=args.refine_intrinsics,
                            robot_sigma=(deg, m), corner_sigma_px=args.corner_sigma,
                            reject_outliers=args.reject_outliers, log=print)
    except ValueError as e:  # bad input: one line naming file/row/image and the fix
        raise CLIError(str(e).splitlines()[0]) from None
    xn, _ = r.frame_names
    s = r.sigma
    print(f"{xn}: translation {r.x_translation.round(6).tolist()} m, sigma rotation "
          f"{(s[:3] * 57.29577951308232).round(5).tolist()} deg, translation {(s[3:6] * 1000).round(4).tolist()} mm")
    flagged = [st.name for st in r.stations if st.flagged]
    print(f"rms {r.rms_px:.4f} px over {len(r.stations_used)} stations; flagged: {', '.join(flagged) or 'none'}")
    print(f"wrote {folder.out / 'handeye.json'}, {folder.out / 'report.md'}, {folder.out / 'residuals.png'}")
    if not r.converged:
        print(f"the adjustment did not converge: {r.summary.brief()}")
        return 1
    return 0
