"""The per-step costs of the dense and sparse paths that their factorisations' flops leave out,
measured end to end on simulated blocks: the sparse path's fixed cost per call (the host
callback, the COO sums and the fronts' Python work) and the dense path's cost per entry of
S (assembly and the damped diagonal).

Run:  python -m benchmarks.linear_solver_overheads [--label L]
      python -m benchmarks.linear_solver_overheads --banded-from RESULTS.json [--label L]

For each block size (`SIZES`, `jaxcal.sim` blocks of about 100 and 360 images) both paths run
MAX_STEPS LM steps without early stopping (warm: after a compiling solve, best of REPEATS);
the time per step of each path minus its factorisation estimate (`solver_cost`) leaves the
common work (linearisation, elimination) plus the path's own overhead. The difference of the
two paths' residuals at each size is fitted as SPARSE_S_PER_CALL - DENSE_S_PER_ENTRY n_c^2
(least squares over the sizes). Writes benchmarks/results/linear-solver-overheads-<label>.json.
Run it alone on a quiet machine.

`--banded-from` fits BANDED_S_PER_CALL instead, from a `benchmarks.uav_shapes --converge`
results file (the simulated blocks here take no band): on each shape, the banded path's time
per step beyond its estimate less the sparse path's beyond its own (both paths do the same
common work and the same assembly), averaged over the shapes, with the constant the banded
estimate already holds added back. The estimates are recomputed from each shape's plan
(host only, nothing compiled). Writes linear-solver-overheads-banded-<label>.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
SIZES = ((200.0, 150.0, 400), (400.0, 300.0, 1500))  # width m, length m, tie points
MAX_STEPS = 20
REPEATS = 3


def _measure(width, length, ties):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxcal.ba as ba
    from jaxcal import sim
    from jaxcal.ba import solver_cost

    block = sim.simulate_block(sim.BlockDesign(width_m=width, length_m=length, height_m=50.0,
                                               num_tie_points=ties, check_per_side=3))
    problem = sim.make_problem(block, seed=1)
    row = {"images": problem.num_images}
    for path in ("dense_cholesky", "sparse_cholesky"):
        opts = ba.SolveOptions(linear_solver=path, covariance=False, ftol=0, xtol=0, gtol=0,
                               max_steps=MAX_STEPS)
        ba.solve(problem, gauge=ba.Gauge.controlled(), options=opts, throw=False)
        runs = [ba.solve(problem, gauge=ba.Gauge.controlled(), options=opts, throw=False)
                for _ in range(REPEATS)]
        best = min(runs, key=lambda r: r.summary.solve_time_s)
        st = best.plan.structure
        est = best.plan.linear_solver_estimates
        row["n_c"] = st.n_c
        row[path] = {"s_per_step": best.summary.solve_time_s / best.summary.iterations,
                     "estimate_s": est[path]}
    row["dense_factor_s"] = solver_cost.dense_seconds(row["n_c"])
    return row


def fit_banded(shapes_json: Path, label: str) -> int:
    """BANDED_S_PER_CALL from a uav_shapes --converge results file (module docstring)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxcal.ba as ba
    from jaxcal.ba import solver_cost as sc

    from .uav_shapes import SHAPES, _problem

    d = json.loads(shapes_json.read_text())
    rows = []
    for r in d["rows"]:
        spec = SHAPES[r["shape"]][1 if d.get("small") else 0]
        problem = _problem(*spec)
        est = {}
        for path in ("banded_cholesky", "sparse_cholesky"):
            plan = ba.analyze(problem, ba.Refine(intrinsics="all"), ba.Gauge.free(),
                              ba.SolveOptions(loss="trivial", linear_solver=path,
                                              covariance=False))
            est[path] = plan.linear_solver_estimates[path]
        meas = {p: r["paths"][p]["per_step_s"] for p in est}
        excess = (meas["banded_cholesky"] - est["banded_cholesky"]) - (
            meas["sparse_cholesky"] - est["sparse_cholesky"])
        rows.append({"shape": r["shape"], "n_img": r["n_img"], "n_c": r["n_c"],
                     "measured_s_per_step": meas, "estimate_s": est,
                     "banded_excess_s": excess})
        print(json.dumps(rows[-1]))
    per_call = sc.BANDED_S_PER_CALL + float(np.mean([x["banded_excess_s"] for x in rows]))
    out = {"benchmark": "linear_solver_overheads",
           "command": f"python -m benchmarks.linear_solver_overheads --banded-from {shapes_json}",
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": d.get("machine"), "source": shapes_json.name, "rows": rows,
           "fit": {"BANDED_S_PER_CALL": max(per_call, 0.0)}}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"linear-solver-overheads-banded-{label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out["fit"]), f"\nwrote {path}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    ap.add_argument("--banded-from", type=Path, default=None,
                    help="a benchmarks.uav_shapes --converge results JSON: fit the banded "
                         "path's per-call cost from it")
    args = ap.parse_args(argv)
    if args.banded_from is not None:
        return fit_banded(args.banded_from, args.label)
    rows = []
    for size in SIZES:
        rows.append(_measure(*size))
        print(json.dumps(rows[-1]))
    # (sparse measured - estimate) - (dense measured - estimate) = per_call - per_entry n_c^2,
    # with the constants the estimates already hold added back (so a rerun refits them)
    from jaxcal.ba import solver_cost as sc

    now = np.array([getattr(sc, "SPARSE_S_PER_CALL", 0.0)
                    - getattr(sc, "DENSE_S_PER_ENTRY", 0.0) * float(r["n_c"]) ** 2 for r in rows])
    y = now + np.array([(r["sparse_cholesky"]["s_per_step"] - r["sparse_cholesky"]["estimate_s"])
                  - (r["dense_cholesky"]["s_per_step"] - r["dense_cholesky"]["estimate_s"])
                  for r in rows])
    A = np.array([[1.0, -float(r["n_c"]) ** 2] for r in rows])
    (per_call, per_entry), *_ = np.linalg.lstsq(A, y, rcond=None)
    out = {"benchmark": "linear_solver_overheads",
           "command": "python -m benchmarks.linear_solver_overheads",
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": {"platform": platform.platform(), "cpus": __import__("os").cpu_count()},
           "max_steps": MAX_STEPS, "repeats": REPEATS, "rows": rows,
           "fit": {"SPARSE_S_PER_CALL": float(per_call),
                   "DENSE_S_PER_ENTRY": float(max(per_entry, 0.0))}}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"linear-solver-overheads-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out["fit"]), f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
