"""`jaxcal simulate --config scenario.toml --out DIR [--overwrite]`: run any scenario set
(format: jaxcal/sim/config.py, examples/scenario.toml) and write the report."""

from __future__ import annotations


def register(sub) -> None:
    from ._common import OVERWRITE_HELP
    from .demo import WORKERS_HELP

    p = sub.add_parser("simulate", help="run a TOML scenario set through the block simulator",
                       description="Simulate every [[scenario]] (a UAV block adjusted by jaxcal, "
                                   "evaluated on check points) and [[dome_law]] check of a TOML "
                                   "file (format: examples/scenario.toml) and write report.md, "
                                   "report.json and PNG plots into --out.")
    p.add_argument("--config", required=True, metavar="FILE",
                   help="scenario TOML file (see examples/scenario.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--trials", type=int, default=None,
                   help="override every scenario's trial count (default: the file's)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help=WORKERS_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..sim.config import load_suite
    from ..sim.dome import run_suite
    from ..sim.report import write_report
    from ._common import CLIError, output_folder
    from .demo import check_workers, print_summary, progress_printer

    if args.trials is not None and args.trials < 1:
        raise CLIError(f"--trials must be >= 1, got {args.trials}.")
    workers = check_workers(args.workers)
    folder = output_folder(args.out, args.overwrite)
    out = folder.out
    try:
        suite = load_suite(args.config)
    except ValueError as e:
        raise CLIError(str(e)) from None
    say = progress_printer()
    say(f"{suite.title}: {len(suite.scenarios)} scenarios + {len(suite.dome_law)} dome-law checks")
    try:
        res = run_suite(suite, progress=say, trials=args.trials, workers=workers)
        with folder as tmp:
            write_report(tmp, res)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print_summary(res["report"], out)
    return 0
