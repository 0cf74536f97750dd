"""`jaxcal simulate --config scenario.toml --out DIR [--overwrite]`: run any scenario set
(format: jaxcal/sim/config.py, examples/scenario.toml) and write the report."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("simulate", help="run a TOML scenario set through the block simulator")
    p.add_argument("--config", required=True, help="scenario TOML file (see examples/scenario.toml)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    p.add_argument("--trials", type=int, default=None, help="override every scenario's trial count")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..sim.config import load_suite
    from ..sim.dome import run_suite
    from ..sim.report import write_report
    from ._common import CLIError, prepare_out_dir
    from .demo import print_summary, progress_printer

    try:
        suite = load_suite(args.config)
    except ValueError as e:
        raise CLIError(str(e)) from None
    out = prepare_out_dir(args.out, overwrite=args.overwrite)
    say = progress_printer()
    say(f"{suite.title}: {len(suite.scenarios)} scenarios + {len(suite.dome_law)} dome-law checks")
    try:
        res = run_suite(suite, progress=say, trials=args.trials)
    except ValueError as e:
        raise CLIError(str(e)) from None
    write_report(out, res)
    print_summary(res["report"], out)
    return 0
