"""`jaxcal colmap-check MODEL_DIR --out DIR`: jaxcal's adjuster against COLMAP's own (Ceres).

Argument parsing and printing only: the comparison (settings, gauge, tolerances, the files
written) is `jaxcal.validate.colmap.crosscheck`, the optional re-adjustment `extras`.
"""

from __future__ import annotations


from ._common import OVERWRITE_HELP, CLIError, name_list, output_folder
from .adjust import _positive_float, _positive_int


def register(sub) -> None:
    p = sub.add_parser("colmap-check", help="cross-check jaxcal's bundle adjustment against COLMAP's (Ceres)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("model_dir", metavar="MODEL_DIR", help="COLMAP sparse model folder (.bin or .txt)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--loss", choices=("trivial", "huber", "cauchy", "soft_l1"), default="trivial",
                   help="robust loss for both adjusters (default trivial, COLMAP's default)")
    p.add_argument("--loss-scale", type=_positive_float, default=1.0, metavar="PX", help="loss scale (px, default 1)")
    p.add_argument("--max-iterations", type=_positive_int, default=100, metavar="N", help="iterations cap (default 100)")
    p.add_argument("--model", default=None, metavar="NAME",
                   help="read every camera as this model ('auto': the most general present); needed "
                        "when the cameras use several models")
    p.add_argument("--no-covariance", action="store_true", help="skip the covariance comparison")
    p.add_argument("--gcp", metavar="FILE", help="extras: GCP/check-point file (jaxcal format, or ODM "
                   "gcp_list.txt) for a controlled re-adjustment written to DIR/extras/model")
    p.add_argument("--check", metavar="NAMES", default="", type=name_list, help="extras: comma-separated GCP names to use as check points")
    p.add_argument("--model-change", metavar="MODEL", help="extras: re-adjust with this camera model "
                   "(e.g. OPENCV), all its parameters refined, written to DIR/extras/model")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..validate.colmap import check_options, crosscheck, extras

    folder = output_folder(args.out, args.overwrite)
    out = folder.out
    check = list(args.check)
    try:
        check_options(args.model_dir, loss_scale=args.loss_scale, max_steps=args.max_iterations,
                      model=args.model, gcp=args.gcp, check=check, model_change=args.model_change)
        with folder as tmp:
            report = crosscheck(args.model_dir, tmp, loss=args.loss, loss_scale=args.loss_scale,
                                max_steps=args.max_iterations, model=args.model,
                                covariance=not args.no_covariance, progress=_progress)
            if args.gcp or args.model_change:
                extras(args.model_dir, tmp / "extras", gcp=args.gcp, model=args.model, check=check,
                       model_change=args.model_change, loss=args.loss, loss_scale=args.loss_scale,
                       max_steps=args.max_iterations, progress=_progress)
    except ValueError as e:  # FormatError included: one line naming file and entity
        raise CLIError(str(e)) from None
    print(f"colmap-check: {'ALL PASS' if report['all_pass'] else 'SOME FAIL'}; "
          f"jaxcal {report['jaxcal_time_s']:.3f} s, COLMAP {report['colmap_time_s']:.3f} s -> {out}")
    return 0 if report["all_pass"] else 1


def _progress(msg: str) -> None:
    print(f"[colmap-check] {msg}", flush=True)  # stdout: stderr is for a failure's one line
