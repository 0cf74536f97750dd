"""`jaxcal sweep CONFIG --out DIR [--scheduler ADDRESS] [--workers N] [--serial]
[--overwrite]`: a grid of simulator scenarios x Monte Carlo trials as Dask tasks (format:
jaxcal/sweep/config.py, examples/sweep/sweep.toml)."""

from __future__ import annotations


def register(sub) -> None:
    from ._common import defaults_formatter

    p = sub.add_parser("sweep", help="run a scenario sweep (grid x trials) on Dask workers",
                       formatter_class=defaults_formatter(),
                       description="Run every cell of the [sweep.axes] grid on every [[scenario]] of "
                                   "CONFIG, trials in batches as Dask tasks. Results stream into "
                                   "DIR/results.csv (one row per trial), DIR/sweep.json counts tasks; "
                                   "rerunning the same command resumes (finished tasks are skipped). "
                                   "DIR/report.md and axis_*.png summarise Z RMSE and dome amplitude.")
    p.add_argument("config", metavar="CONFIG", help="sweep TOML: a scenario file plus [sweep] "
                                                    "(see examples/sweep/sweep.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (resumed if it holds this sweep)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a running Dask scheduler (tcp://host:8786); default a LocalCluster")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    p.add_argument("--serial", action="store_true",
                   help="run the tasks one after another in this process (no Dask)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for --scheduler to answer")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a DIR holding another sweep (never merged)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..sweep import SweepError, run_sweep
    from ..sweep.run import print_progress
    from ._common import CLIError

    if args.serial and args.scheduler:
        raise CLIError("--serial and --scheduler exclude each other; drop one.")
    if args.connect_timeout <= 0:
        raise CLIError(f"--connect-timeout must be > 0 s, got {args.connect_timeout:g}.")
    try:
        state = run_sweep(args.config, args.out, workers=args.workers, scheduler=args.scheduler,
                          serial=args.serial, overwrite=args.overwrite,
                          connect_timeout_s=args.connect_timeout, progress=print_progress)
    except SweepError as e:
        raise CLIError(str(e)) from None
    print(f"{state['tasks_done']}/{state['tasks_total']} tasks done ({state['resumed_tasks']} resumed, "
          f"{state['tasks_failed']} failed), {state['rows']} rows, {state['wall_s']:.1f} s -> "
          f"{args.out}/results.csv, report.md")
    return 1 if state["tasks_failed"] else 0
