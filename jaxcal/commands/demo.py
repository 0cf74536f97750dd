"""`jaxcal demo [--out DIR] [--quick] [--overwrite]`: the dome-effect comparison on the
embedded default block (nadir self-cal, pre-cal fixed / as prior, obliques, cross strips,
RTK positions, f drift, dk1 dome law) -> DIR/report.md, report.json, PNG plots."""

from __future__ import annotations

import sys
import time


def register(sub) -> None:
    p = sub.add_parser("demo", help="dome-effect demo: self-calibration vs pre-calibration, obliques, RTK")
    p.add_argument("--out", default="jaxcal_demo", help="output directory (default: jaxcal_demo)")
    p.add_argument("--quick", action="store_true", help="smaller block, one trial per scenario (< 60 s)")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    p.add_argument("--trials", type=int, default=None, help="Monte Carlo trials per scenario (override)")
    p.set_defaults(func=run)


def progress_printer():
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return say


def run(args) -> int:
    from .._compile import fast_compile
    from ..sim.dome import demo_suite, run_suite
    from ..sim.report import write_report
    from ._common import CLIError, prepare_out_dir

    if args.trials is not None and args.trials < 1:
        raise CLIError(f"--trials must be >= 1, got {args.trials}.")
    out = prepare_out_dir(args.out, overwrite=args.overwrite)
    if args.quick:  # few solves per compile: unoptimised compiles win; with trials they lose
        fast_compile()
    say = progress_printer()
    suite = demo_suite(quick=args.quick)
    say(f"{suite.title}: {len(suite.scenarios)} scenarios + {len(suite.dome_law)} dome-law checks"
        f"{' (quick)' if args.quick else ''}")
    res = run_suite(suite, progress=say, trials=args.trials)
    say("writing report and plots")
    write_report(out, res)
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
