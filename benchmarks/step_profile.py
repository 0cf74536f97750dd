"""Where an LM step's time goes on large UAV blocks: the per-phase profile of the stepped
solve.

Run:  python -m benchmarks.step_profile [--grid STRIPS PER_STRIP ...] [--steps N]
                                          [--linear-solver PATH] [--label L]

Each grid (`uav_grid.make_uav_grid`, 80 % forward / 60 % side overlap, 40 points per image, a
BAL camera per image) is solved for a fixed number of LM steps (ftol, xtol, gtol 0), once to
compile and once under `jaxcal.ba.execution.stepped.profile_phases()`, which waits for each
phase and adds up its wall time: `evaluate` (residuals at the trial), `jacobians` and
`linearize` (the terms' rows and their normal blocks), `eliminate` (the points' Schur
complement: S's blocks), `factor` (the dense path's Cholesky) and `descend` (the linear
solve and back-substitution; the sparse path's host factorisation runs inside it and is
timed on its own as `host_sparse_solve`, with its flop count and rate), `advance`, `start`
and `finish`. Writes benchmarks/results/step-profile-<label>.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

from .uav_shapes import _problem

RESULTS = Path(__file__).resolve().parent / "results"


def profile(strips, per_strip, steps, linear_solver):
    import jaxcal.ba as ba
    from jaxcal.ba import sparse
    from jaxcal.ba.execution.stepped import profile_phases

    problem = _problem(strips, per_strip, 0.8, 0.6)
    refine, gauge = ba.Refine(intrinsics="all"), ba.Gauge.free()
    opts = ba.SolveOptions(max_steps=steps, ftol=0.0, xtol=0.0, gtol=0.0, covariance=False,
                           linear_solver=linear_solver, execution="stepped")
    print(f"grid {strips} x {per_strip}: {problem.num_images} images, {problem.num_points} "
          f"points, {problem.num_observations} observations", flush=True)
    ba.solve(problem, refine=refine, gauge=gauge, options=opts, throw=False)  # compiles
    host = {"seconds": 0.0, "calls": 0, "flops": 0.0}
    solve = sparse.SymbolicCholesky.solve

    def timed_solve(self, vals, b):  # the host factorisation inside `descend`
        t = time.perf_counter()
        try:
            return solve(self, vals, b)
        finally:
            host["seconds"] += time.perf_counter() - t
            host["calls"] += 1
            host["flops"] = self.flops

    sparse.SymbolicCholesky.solve = timed_solve
    try:
        with profile_phases() as rec:
            t0 = time.perf_counter()
            res = ba.solve(problem, refine=refine, gauge=gauge, options=opts, throw=False)
            wall = time.perf_counter() - t0
    finally:
        sparse.SymbolicCholesky.solve = solve
    s = res.summary
    total = sum(v[0] for v in rec.values())
    phases = {k: {"seconds": v[0], "calls": v[1], "ms_per_call": 1e3 * v[0] / max(v[1], 1),
                  "share": v[0] / total} for k, v in sorted(rec.items(), key=lambda kv: -kv[1][0])}
    row = {"strips": strips, "images_per_strip": per_strip, "n_img": problem.num_images,
           "n_pt": problem.num_points, "n_obs": problem.num_observations,
           "n_c": res.plan.structure.n_c, "linear_solver": s.linear_solver,
           "iterations": int(s.iterations), "accepted": int(s.accepted_steps),
           "solve_s": float(s.solve_time_s), "wall_s": wall, "phases_total_s": total,
           "phases": phases}
    if host["calls"]:
        row["host_sparse_solve"] = {
            "seconds": host["seconds"], "calls": host["calls"],
            "ms_per_call": 1e3 * host["seconds"] / host["calls"],
            "factor_flops": host["flops"],
            "gflop_per_s": host["flops"] * host["calls"] / host["seconds"] / 1e9}
    for k, v in phases.items():
        print(f"  {k:10s} {v['seconds']:8.3f} s  {v['calls']:4d} calls  "
              f"{v['ms_per_call']:9.2f} ms/call  {100 * v['share']:5.1f} %", flush=True)
    if host["calls"]:
        h = row["host_sparse_solve"]
        print(f"  (host sparse solve inside descend: {h['seconds']:.3f} s, "
              f"{h['ms_per_call']:.1f} ms/call, {h['gflop_per_s']:.2f} GFLOP/s)", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", nargs="+", type=int, default=[32, 32],
                    help="STRIPS PER_STRIP pairs, e.g. 32 32 55 55")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--linear-solver", default="auto")
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    if len(args.grid) % 2:
        ap.error("--grid takes STRIPS PER_STRIP pairs")
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = [profile(a, b, args.steps, args.linear_solver)
            for a, b in zip(args.grid[::2], args.grid[1::2])]
    out = {"meta": {"benchmark": "step_profile"},
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "command": "python -m benchmarks.step_profile " + " ".join(argv or sys.argv[1:]),
           "steps": args.steps,
           "machine": {"platform": platform.platform(), "device": str(jax.devices()[0]),
                       "jax": jax.__version__},
           "rows": rows}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"step-profile-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
