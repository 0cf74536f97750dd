"""`jaxcal literature --out DIR [--only IDS] [--trials N] [--scenarios DIR] [--overwrite]`:
run the published dome-effect and calibration findings (examples/literature/) through the
simulator and write literature.json, report.md and PNGs."""

from __future__ import annotations


def register(sub) -> None:
    from ._common import OVERWRITE_HELP

    p = sub.add_parser("literature", help="reproduce published dome-effect findings with the simulator",
                       description="Run every finding of jaxcal.sim.literature (one scenario file each "
                                   "in examples/literature/) with Monte Carlo trials, test its claim on "
                                   "the simulated numbers (reproduced / partly / not), locate where a "
                                   "failed claim holds, and write literature.json, report.md and PNGs.")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--only", metavar="IDS", default=None,
                   help="comma list of finding ids or numbers (1-7); default all")
    p.add_argument("--trials", type=int, default=None,
                   help="override every scenario's Monte Carlo trials (default: the files')")
    p.add_argument("--scenarios", metavar="DIR", default=None,
                   help="folder of the scenario files (default: examples/literature/)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..sim.literature import run_literature, scenarios_dir, select
    from ..sim.literature_report import write_report
    from ._common import CLIError, output_folder
    from .demo import progress_printer

    try:
        findings = select(args.only)
    except ValueError as e:
        raise CLIError(str(e)) from None
    if args.trials is not None and args.trials < 2:
        raise CLIError(f"--trials must be >= 2 (the checks need a Monte Carlo spread), got {args.trials}.")
    directory = Path(args.scenarios) if args.scenarios else scenarios_dir()
    missing = [f.scenario_file for f in findings if not (directory / f.scenario_file).is_file()]
    if missing:
        raise CLIError(f"scenario file(s) {missing} not found in {directory}; pass --scenarios DIR "
                       "(the examples/literature/ folder of a jaxcal checkout).")
    folder = output_folder(args.out, args.overwrite)
    say = progress_printer()
    try:
        res = run_literature(findings, directory=directory, trials=args.trials, progress=say)
        with folder as tmp:
            doc = write_report(tmp, res)
    except ValueError as e:
        raise CLIError(str(e)) from None
    for f in doc["findings"]:
        print(f"{f['id']:28s} {f['status']}")
    print(f"report: {folder.out}/report.md")
    return 0
