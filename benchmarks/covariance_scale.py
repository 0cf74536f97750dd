"""Covariance for every camera and point on large blocks: the selected inverse's time against
the solve's, and its agreement with the dense inverse where that still fits.

Run:  python -m benchmarks.covariance_scale [--grid STRIPS PER_STRIP] [--max-steps N]
                                             [--dense-check] [--label L]

The block is `uav_grid.make_uav_grid`'s nadir grid (80 % forward / 60 % side overlap, 40
points per image, a BAL camera per image). It is solved with the sparse Cholesky path to
convergence (or --max-steps) and SolveOptions(covariance_inverse="selected"); the times
recorded are the solve's (compilation excluded), the covariance's (S at the solution, its
selected inverse), and those of `pose_sigmas()` (every image's 6 x 6 block) and
`point_sigmas()` (every point's 3 x 3). The target (the solver-at-scale issue): the
covariance and both sigma sets in at most the solve time at 1000 images.

--dense-check also takes the dense inverse of the same solution (possible up to a few
thousand camera-side unknowns) and records the largest relative differences of the pose and
point sigmas. Writes benchmarks/results/covariance-scale-<label>.json.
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


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _rel(a, b) -> float:
    import numpy as np

    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.max(np.abs(a[ok] - b[ok])) / np.max(np.abs(b[ok])))


def run(strips, per_strip, max_steps, dense_check):
    import jaxcal.ba as ba

    problem = _problem(strips, per_strip, 0.8, 0.6)
    refine, gauge = ba.Refine(intrinsics="all"), ba.Gauge.free()
    print(f"grid {strips} x {per_strip}: {problem.num_images} images, {problem.num_points} "
          f"points, {problem.num_observations} observations", flush=True)

    def solve(how):
        opts = ba.SolveOptions(max_steps=max_steps, linear_solver="sparse_cholesky",
                               covariance_inverse=how)
        return ba.solve(problem, refine=refine, gauge=gauge, options=opts, throw=False)

    res, wall = _timed(lambda: solve("selected"))
    s = res.summary
    if res.covariance is None:
        raise SystemExit(f"no covariance: {s.covariance_warning}")
    pose, pose_s = _timed(res.pose_sigmas)
    point, point_s = _timed(res.point_sigmas)
    row = {"strips": strips, "images_per_strip": per_strip, "n_img": problem.num_images,
           "n_pt": problem.num_points, "n_obs": problem.num_observations,
           "n_c": res.plan.structure.n_c, "iterations": int(s.iterations),
           "termination": s.termination, "final_cost": float(s.final_cost),
           "solve_s": float(s.solve_time_s), "compile_s": float(s.compile_time_s),
           "wall_s": wall, "covariance_s": float(s.covariance_time_s),
           "pose_sigmas_s": pose_s, "point_sigmas_s": point_s,
           "factor_entries": int(res.covariance.camera_cov_unscaled.an.total),
           "column_solves": len(res.covariance.camera_cov_unscaled._columns)}
    row["covariance_over_solve"] = (row["covariance_s"] + pose_s + point_s) / row["solve_s"]
    print(f"  solve {row['solve_s']:.2f} s ({row['iterations']} steps), covariance "
          f"{row['covariance_s']:.2f} s, pose sigmas {pose_s:.2f} s, point sigmas "
          f"{point_s:.2f} s: {row['covariance_over_solve']:.2f}x the solve", flush=True)
    if dense_check:
        d = solve("dense")
        row["dense_covariance_s"] = float(d.summary.covariance_time_s)
        dp = d.pose_sigmas()
        row["max_rel_diff"] = {"sigma_position": _rel(pose[0], dp[0]),
                               "sigma_rotation": _rel(pose[1], dp[1]),
                               "point_sigmas": _rel(point, d.point_sigmas())}
        print(f"  against the dense inverse: {row['max_rel_diff']}", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", nargs=2, type=int, default=[32, 32], metavar=("STRIPS", "PER"))
    ap.add_argument("--max-steps", type=int, default=100)
    ap.add_argument("--dense-check", action="store_true")
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    row = run(args.grid[0], args.grid[1], args.max_steps, args.dense_check)
    out = {"meta": {"benchmark": "covariance_scale"},
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "command": "python -m benchmarks.covariance_scale " + " ".join(argv or sys.argv[1:]),
           "machine": {"platform": platform.platform(), "device": str(jax.devices()[0]),
                       "jax": jax.__version__},
           "rows": [row]}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"covariance-scale-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
