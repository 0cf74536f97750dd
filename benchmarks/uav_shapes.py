"""UAV block shapes beside benchmarks/uav_grid.py's grid: does linear_solver="auto" pick a
path within AUTO_TOLERANCE of the fastest one on each?

Run:  python -m benchmarks.uav_shapes [--small] [--shapes NAME...] [--steps N | --converge]
                                        [--repeats R] [--label L]

Shapes (`SHAPES`, all from `uav_grid.make_uav_grid` with its strips, overlaps and camera
parameterised, `uav_grid.SHAPES`): square and rectangular blocks at 60-80 % forward / side
overlap, square footprints, a corridor (2 long strips), a double grid (cross strips at the
block's strip spacing), a grid with three cross strips and a 3000-image grid; `--small`
scales each to about 100-250 images. Beside them the BAL suite's synthetic-250 strip (a sequence, where the band is
narrow), so a constant fitted on the grids is checked where the banded path should win. For each shape every linear-solver path (`jaxcal.ba.solve` with
SolveOptions(linear_solver=...)) runs a fixed number of LM steps (ftol, xtol, gtol 0: no
early stop), after a warm-up solve that compiles; the time per step is the solve time
(compilation excluded) over the steps taken. The auto choice and its estimates
(`Plan.linear_solver_estimates`) are recorded beside the measured times, and whether auto's
path is within AUTO_TOLERANCE of the fastest. Writes benchmarks/results/uav-shapes-<label>.json.

A fixed number of steps favours pcg: its inexact steps are cheaper but gain less, and the
first, hard-damped steps take few iterations. `--converge` compares what a user waits for
instead: every path solves to the default tolerances (at most CONVERGE_MAX_STEPS steps), and
the fastest is the quickest solve among the paths whose final cost is within COST_RTOL of the
lowest (a path that stops above the minimum is not faster, it is short).
Ceres is not run here (benchmarks/bal.py runs it on the uav-grid problems).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

from . import uav_grid

RESULTS = Path(__file__).resolve().parent / "results"
AUTO_TOLERANCE = 1.15
CONVERGE_MAX_STEPS = 200
COST_RTOL = 1e-6
PATHS = ("dense_cholesky", "banded_cholesky", "sparse_cholesky", "pcg")
# the UAV block shapes (uav_grid.SHAPES: full size, --small size) and, not a UAV block, the
# BAL suite's synthetic strip (benchmarks/synthetic_bal.py), a sequence whose narrow band the
# banded path was built for; the same size either way
SHAPES = {**uav_grid.SHAPES, "synthetic-250": (("bal", "synthetic-250"), ("bal", "synthetic-250"))}


def _problem(*spec):
    """A shape's problem: a UAV grid (a `uav_grid.SHAPES` spec, 40 points per image) or
    ("bal", name) for a generated problem of `bal.GENERATED` (seed 0)."""
    from jaxcal.io.bal import problem_from_bal_arrays

    if spec[0] == "bal":
        from .bal import GENERATED

        a = GENERATED[spec[1]][0](0)
    else:
        a = uav_grid.make_shape(spec, points_per_image=40)
    return problem_from_bal_arrays(a["cameras"], a["points"], a["camera_index"],
                                   a["point_index"], a["pixels"])


def run_shape(name, spec, steps, repeats=1):
    """Times per LM step (s) of every path and the auto choice on one shape; steps=None:
    every path to convergence, compared by solve time (module docstring)."""
    import jaxcal.ba as ba

    problem = _problem(*spec)
    refine, gauge = ba.Refine(intrinsics="all"), ba.Gauge.free()

    def options(path):
        if steps is None:
            return ba.SolveOptions(loss="trivial", max_steps=CONVERGE_MAX_STEPS,
                                   covariance=False, linear_solver=path)
        return ba.SolveOptions(loss="trivial", max_steps=steps, ftol=0.0, xtol=0.0, gtol=0.0,
                               covariance=False, linear_solver=path)

    auto_plan = ba.analyze(problem, refine, gauge, options("auto"))
    grid = spec[0] != "bal"
    row = {"shape": name, "strips": spec[0] if grid else None,
           "images_per_strip": spec[1] if grid else None,
           "forward_overlap": spec[2] if grid else None, "side_overlap": spec[3] if grid else None,
           "n_img": problem.num_images, "n_pt": problem.num_points,
           "n_obs": problem.num_observations, "n_c": auto_plan.structure.n_c,
           "auto": auto_plan.structure.linear_solver,
           "estimates_s": dict(auto_plan.linear_solver_estimates), "paths": {}}
    for path in PATHS:
        try:
            ba.solve(problem, refine=refine, gauge=gauge, options=options(path), throw=False)
            runs = []
            for _ in range(repeats):  # the fastest of `repeats` warm solves
                t0 = time.perf_counter()
                r = ba.solve(problem, refine=refine, gauge=gauge, options=options(path),
                             throw=False)
                runs.append((r.summary.solve_time_s, time.perf_counter() - t0, r))
            _, wall, r = min(runs, key=lambda x: x[0])
        except ValueError as e:  # a path the plan refuses for this shape
            row["paths"][path] = {"error": str(e)}
            continue
        s = r.summary
        row["paths"][path] = {"solve_s": float(s.solve_time_s), "wall_s": wall,
                              "iterations": int(s.iterations),
                              "per_step_s": float(s.solve_time_s) / max(int(s.iterations), 1),
                              "final_cost": float(s.final_cost),
                              "termination": str(s.termination),
                              "used": str(s.linear_solver)}
        v = row["paths"][path]
        print(f"  {name} {path}: {v['per_step_s']:.4f} s/step, {v['iterations']} steps, "
              f"{v['solve_s']:.3f} s, cost {v['final_cost']:.6g}", flush=True)
    done = {p: v for p, v in row["paths"].items() if "per_step_s" in v}
    if steps is None:  # to convergence: the solve time, among paths that reached the minimum
        best = min(v["final_cost"] for v in done.values())
        times = {p: v["solve_s"] for p, v in done.items()
                 if v["final_cost"] <= best * (1 + COST_RTOL)}
        row["short_of_minimum"] = sorted(set(done) - set(times))
        if row["auto"] not in times:  # auto stopped above the minimum: no ratio flatters it
            row["fastest"] = min(times, key=times.__getitem__)
            row["auto_over_fastest"] = None
            row["auto_within_tolerance"] = False
            return row
    else:
        times = {p: v["per_step_s"] for p, v in done.items()}
    fastest = min(times, key=times.__getitem__)
    row["fastest"] = fastest
    row["auto_over_fastest"] = times[row["auto"]] / times[fastest]
    row["auto_within_tolerance"] = bool(row["auto_over_fastest"] <= AUTO_TOLERANCE)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--small", action="store_true", help="each shape at ~100-250 images")
    ap.add_argument("--shapes", nargs="*", default=None, help=f"of {list(SHAPES)}")
    ap.add_argument("--steps", type=int, default=5, help="LM steps per path, no early stop")
    ap.add_argument("--repeats", type=int, default=1, help="warm solves per path; the fastest counts")
    ap.add_argument("--converge", action="store_true",
                    help="every path to convergence instead, compared by solve time")
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    names = args.shapes or list(SHAPES)
    rows = []
    for name in names:
        spec = SHAPES[name][1 if args.small else 0]
        if spec is None:
            print(f"  {name}: no small size, skipped", flush=True)
            continue
        rows.append(run_shape(name, spec, None if args.converge else args.steps,
                              args.repeats))
    out = {"benchmark": "uav_shapes",
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "command": "python -m benchmarks.uav_shapes " + " ".join(argv or sys.argv[1:]),
           "small": bool(args.small), "steps": None if args.converge else args.steps,
           "converge": bool(args.converge), "repeats": args.repeats,
           "auto_tolerance": AUTO_TOLERANCE,
           "machine": {"platform": platform.platform(), "device": str(jax.devices()[0]),
                       "jax": jax.__version__},
           "rows": rows}
    # "rows" beside a top-level "benchmark": make_docs reads meta.benchmark only under "meta"
    out["meta"] = {"benchmark": "uav_shapes"}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"uav-shapes-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    for r in rows:
        ratio = r["auto_over_fastest"]
        print(f"{r['shape']}: auto {r['auto']}, fastest {r['fastest']}, auto/fastest "
              + (f"{ratio:.2f}" if ratio is not None else "- (auto stopped above the minimum)"))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
