"""`jaxcal demo [--out DIR] [--quick] [--overwrite]`: the dome-effect comparison on the
embedded default block (nadir self-cal, pre-cal fixed / as prior, obliques, cross strips,
RTK positions, f drift, dk1 dome law) -> DIR/report.md, report.json, PNG plots."""

from __future__ import annotations

import time


def register(sub) -> None:

    from ._common import OVERWRITE_HELP, defaults_formatter

    p = sub.add_parser("demo", help="dome-effect demo: self-calibration vs pre-calibration, obliques, RTK",
                       description="The dome-effect comparison on the embedded default UAV block: nadir "
                                   "self-calibration, pre-calibration fixed / as prior, obliques, cross "
                                   "strips, RTK positions, focal drift and the dk1 dome law. Writes "
                                   "report.md, report.json and PNG plots into --out.",
                       formatter_class=defaults_formatter())
    p.add_argument("--out", default="jaxcal_demo", metavar="DIR", help="output folder")
    p.add_argument("--quick", action="store_true", help="smaller block, one trial per scenario (< 60 s)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.add_argument("--trials", type=int, default=None,
                   help="Monte Carlo trials per scenario (default: each scenario's own)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help=WORKERS_HELP)
    p.set_defaults(func=run, before_backend=_quick_compiles)


def _quick_compiles(args) -> None:
    """--quick: unoptimised XLA compiles (few solves per compile, so they win; with trials
    they lose). Called by `jaxcal.cli` before JAX's backend starts, the only moment XLA reads
    its flags; the --workers processes inherit them, so every process compiles alike. Where the
    backend runs already (`main([...])` inside a Python process that used JAX) nothing is
    changed: the flags would reach only the workers, which would then compute otherwise."""
    from ..sim.workers import backend_started

    if args.quick and not backend_started():
        from ..runtime.compile import fast_compile

        fast_compile()


WORKERS_HELP = ("processes that run the scenarios, one block's scenarios in each (default: the "
                "number of cores; 1: one after another in this process); the report is the same for any N")


def check_workers(workers: int | None) -> int:
    """--workers N as a count (None: the number of cores); CLIError below 1."""
    from ..sim.workers import default_workers
    from ._common import CLIError

    if workers is None:
        return default_workers()
    if workers < 1:
        raise CLIError(f"--workers must be >= 1, got {workers}.")
    return workers


def progress_printer():
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", flush=True)  # stdout: stderr is for errors

    return say


def run(args) -> int:
    from ..sim.dome import demo_suite, run_suite
    from ..sim.report import write_report
    from ._common import CLIError, output_folder

    if args.trials is not None and args.trials < 1:
        raise CLIError(f"--trials must be >= 1, got {args.trials}.")
    workers = check_workers(args.workers)
    folder = output_folder(args.out, args.overwrite)
    out = folder.out
    say = progress_printer()
    suite = demo_suite(quick=args.quick)
    say(f"{suite.title}: {len(suite.scenarios)} scenarios + {len(suite.dome_law)} dome-law checks"
        f"{' (quick)' if args.quick else ''}")
    res = run_suite(suite, progress=say, trials=args.trials, workers=workers)
    say("writing report and plots")
    with folder as tmp:
        write_report(tmp, res)
    print_summary(res["report"], out)
    return 0


def print_summary(rep: dict, out) -> None:
    print(f"{'scenario':28s} {'Z RMSE mm':>10s} {'XY RMSE mm':>10s} {'dome mm':>9s} {'corr f-k1':>9s}")
    for s in rep["scenarios"]:
        c = "-" if s["corr_f_k1"] is None else f"{s['corr_f_k1']:.3f}"
        print(f"{s['name']:28s} {1000 * s['z_rmse_m']:10.1f} {1000 * s['xy_rmse_m']:10.1f} "
              f"{1000 * s['dome_amplitude_m']:+9.1f} {c:>9s}")
    for e in rep["dome_law"]:
        print(f"dome law dk1={e['dk1']:+g} D={e['width_m']:g} H={e['height_m']:g}: predicted "
              f"{1000 * e['predicted_m']:+.1f} mm, measured {1000 * e['measured_m']:+.1f} mm")
    print(f"report: {out}/report.md  ({rep.get('time_s', 0):.0f} s)")
