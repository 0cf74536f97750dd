"""`jaxcal adjust PROBLEM --out DIR`: bundle-adjust a BAL file (or a COLMAP model folder).

Writes DIR/report.json (costs in the Ceres convention, 0.5 * sum of squared weighted
residuals, px^2; RMS in px; iterations; termination; compile and solve time; sizes; the
solver's full report), the adjusted problem in the input's format (DIR/adjusted.txt for BAL,
DIR/adjusted/ for COLMAP) and DIR/summary.txt. Progress per iteration goes to the terminal.
Argument parsing and printing only: the pipeline is `jaxcal.workflows.adjust.adjust_file`.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._common import (OVERWRITE_HELP, CLIError, add_control_statistics, check_camera_model,
                      name_list, output_folder)

LOSS_CHOICES = ("trivial", "huber", "cauchy", "soft_l1")


def register(sub) -> None:
    p = sub.add_parser(
        "adjust",
        help="bundle-adjust a BAL problem (.txt/.txt.bz2) or a COLMAP model folder",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("problem", metavar="PROBLEM", help="BAL file (.txt or .txt.bz2) or COLMAP sparse model folder")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --overwrite)")
    p.add_argument("--max-iterations", type=_positive_int, default=None, metavar="N",
                   help="maximum LM iterations (default 100; 500 with --gcp/--positions, whose runs "
                        "stop at a relative cost decrease of 1e-10)")
    p.add_argument("--loss", choices=LOSS_CHOICES, default=None,  # None: the library's default
                   help="robust loss (default trivial; with --gcp/--positions the tie points get "
                        "Huber at 3 sigma unless a loss is given, and the markers none)")
    p.add_argument("--loss-scale", type=_positive_float, default=1.0, metavar="PX",
                   help="robust loss scale in pixels (default 1)")
    p.add_argument("--linear-solver", choices=("auto", "dense", "banded", "sparse", "pcg", "cholesky"),
                   default="auto",
                   help="reduced camera system: dense, banded (block-tridiagonal) or sparse "
                        "(supernodal) Cholesky, Schur-Jacobi PCG, cholesky (banded where the "
                        "band is narrow, else dense) or auto (default)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--calibration", metavar="calib.json",
                   help="jaxcal calibration.json (from `jaxcal calibrate`) for the problem's cameras")
    p.add_argument("--calibration-mode", choices=("fixed", "prior"), default=None,
                   help="hold the calibration's intrinsics fixed, or use them as a prior (mean, sigma, correlation)")
    p.add_argument("--points-behind", choices=("drop", "error", "keep"), default="drop",
                   help="BAL points behind all their cameras at the start: drop them (default, reported), "
                        "refuse the file, or keep them")
    p.add_argument("--no-covariance", action="store_true", help="skip posterior intrinsic covariance")
    p.add_argument("--point-covariance", action="store_true",
                   help="also write point_sigmas.npy beside report.json: (n_points, 3), each "
                        "point's posterior sigma along X, Y, Z in m (NaN where held)")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    g = p.add_argument_group("ground control (COLMAP models; writes report.md/.html/.json, PNGs, "
                             "adjusted/ georeferenced, exports/)")
    g.add_argument("--gcp", metavar="FILE", help="GCP / check-point file: ODM gcp_list.txt, jaxcal text "
                   "format, OpenSfM ground_control_points.json or Metashape markers XML")
    g.add_argument("--check", metavar="NAMES", default="", type=name_list,
                   help="comma-separated GCP names used only as check points (never in the adjustment)")
    g.add_argument("--check-loo", action="store_true",
                   help="leave-one-out: each GCP in turn a check point (the honest accuracy with few GCPs)")
    g.add_argument("--gcp-sigma", type=_positive_float, nargs=2, metavar=("XY", "Z"),
                   help="GCP coordinate sigmas in m, replacing the file's")
    g.add_argument("--marker-sigma", type=_positive_float, metavar="PX",
                   help="sigma of the GCP image observations in px (default: how well their rays meet)")
    g.add_argument("--positions", metavar="FILE",
                   help="camera positions (RTK/PPK/GNSS): 'image X Y Z [sigma_xy sigma_z]' lines, "
                        "optional first line 'CRS EPSG:xxxx' (default EPSG:4326: lat lon h)")
    g.add_argument("--position-sigma", type=_positive_float, nargs=2, default=(5.0, 10.0), metavar=("XY", "Z"),
                   help="camera-position sigmas in m where the file gives none (default 5 10)")
    add_control_statistics(g)
    p.set_defaults(func=run)


def _positive_int(s: str) -> int:
    import argparse

    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}")
    return v


def _positive_float(s: str) -> float:
    import argparse

    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {s!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {s!r}")
    return v


def run(args) -> int:
    if args.gcp or args.positions:
        return _run_block(args)
    if args.check or args.check_loo or args.gcp_sigma or args.marker_sigma:
        raise CLIError("--check, --check-loo, --gcp-sigma and --marker-sigma need --gcp FILE.")
    if args.gcp_accuracy or args.no_snooping or args.camera_model:
        raise CLIError("--gcp-accuracy, --no-snooping and --camera-model need --gcp FILE or "
                       "--positions FILE (a COLMAP model with control).")
    from ..workflows.adjust import adjust_file

    path = Path(args.problem)
    if (args.calibration is None) != (args.calibration_mode is None):
        raise CLIError("--calibration and --calibration-mode fixed|prior go together; give both or neither.")
    out = output_folder(args.out, args.overwrite).out  # refuse early, before a long read/solve
    try:
        done = adjust_file(path, out, overwrite=args.overwrite, max_steps=args.max_iterations, loss=args.loss,
                           loss_scale_px=args.loss_scale, linear_solver=args.linear_solver,
                           calibration=args.calibration, calibration_mode=args.calibration_mode,
                           points_behind=args.points_behind, covariance=not args.no_covariance,
                           verbose=not args.quiet, point_covariance=args.point_covariance,
                           log=lambda msg: print(f"jaxcal adjust: {msg}", flush=True),
                           note=lambda msg: print(f"jaxcal adjust: note: {msg}", flush=True))
    except ValueError as e:  # FormatError included: one line naming the file
        raise CLIError(str(e)) from None
    report = done.report
    print(done.result.summary.brief())
    print(f"wrote {done.report_path}, {done.adjusted_path}, {done.summary_path}")
    if report["termination"] in ("diverged", "nonfinite", "failed"):
        print(f"jaxcal adjust: error: solve ended {report['termination']}: {report['termination_message']}",
              file=sys.stderr)
        return 1
    return 0


def _run_block(args) -> int:
    from ..workflows.block import adjust_with_control

    if not Path(args.problem).is_dir():
        raise CLIError(f"--gcp / --positions need a COLMAP model folder as PROBLEM; {args.problem} is "
                       f"not a folder (BAL files carry no image names to tie control points to).")
    if (args.calibration is None) != (args.calibration_mode is None):
        raise CLIError("--calibration and --calibration-mode fixed|prior go together; give both or neither.")
    check_camera_model(args.camera_model)
    if (args.check or args.check_loo or args.gcp_sigma or args.marker_sigma) and not args.gcp:
        raise CLIError("--check, --check-loo, --gcp-sigma and --marker-sigma need --gcp FILE.")
    try:
        rep = adjust_with_control(
            args.problem, args.out, gcp=args.gcp, check=args.check, check_loo=args.check_loo,
            gcp_sigma=args.gcp_sigma, positions=args.positions, position_sigma=tuple(args.position_sigma),
            marker_sigma_px=args.marker_sigma, calibration=args.calibration,
            calibration_mode=args.calibration_mode,
            loss=args.loss, loss_scale_px=args.loss_scale, max_steps=args.max_iterations,
            overwrite=args.overwrite,
            gcp_accuracy=args.gcp_accuracy, snooping=not args.no_snooping,
            snooping_alpha=args.snooping_alpha, camera_model=args.camera_model,
            point_covariance=args.point_covariance,
            progress=lambda msg: print(f"jaxcal adjust: {msg}", flush=True))
    except ValueError as e:  # FormatError included: one line naming file:line
        raise CLIError(str(e)) from None
    c = rep["check_rmse_m"]
    print(f"adjust: {rep['images_registered']}/{rep['images_total']} images, RMS {rep['rms_px']:.3f} px, "
          f"datum {rep['datum']}; check RMSE ({rep['check_rmse_source']}) X {_m(c['x'])} Y {_m(c['y'])} "
          f"Z {_m(c['z'])} m; {rep['termination']} -> {args.out}/report.md")
    return 0 if rep["termination"] not in ("diverged", "nonfinite", "failed") else 1


def _m(v) -> str:
    return "n/a" if v is None or v != v else f"{v:.3f}"
