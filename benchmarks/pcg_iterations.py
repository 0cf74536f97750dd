"""PCG's iterations per LM step against the camera graph's diameter: the fit behind
`jaxcal.ba.solver_cost.PCG_ITERATIONS_PER_HOP`.

Run:  python -m benchmarks.pcg_iterations [--shapes NAME...] [--steps N] [--label L]

Each shape (`uav_shapes.SHAPES`' small sizes and grids of `uav_grid.make_uav_grid`) runs
`--steps` LM steps with SolveOptions(linear_solver="pcg") and `jaxcal.ba.linear.PCG_DEBUG`
on, which prints every PCG solve's iteration count; the mean over the solves is set against
`solver_cost.graph_diameter` of the plan's image pairs, and the ratio's median is the fit.
Iterations only: no timing, so a loaded machine does not change the result.
Writes benchmarks/results/pcg-iterations-<label>.json.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import io
import json
import platform
import re
import sys
from pathlib import Path

from .uav_shapes import SHAPES, _problem

RESULTS = Path(__file__).resolve().parent / "results"
GRIDS = {"grid-8x8": (8, 8, 0.8, 0.6), "grid-20x20": (20, 20, 0.8, 0.6),
         "grid-32x32": (32, 32, 0.8, 0.6), "grid-55x55": (55, 55, 0.8, 0.6)}


def measure(name, spec, steps):
    import numpy as np

    import jaxcal.ba as ba
    from jaxcal.ba.solver_cost import graph_diameter

    problem = _problem(*spec)
    refine, gauge = ba.Refine(intrinsics="all"), ba.Gauge.free()
    opts = ba.SolveOptions(max_steps=steps, ftol=0.0, xtol=0.0, gtol=0.0, covariance=False,
                           linear_solver="pcg")
    # (covariance on: the plan then lists the image pairs pcg itself never needs)
    plan = ba.analyze(problem, refine, gauge, dataclasses.replace(opts, covariance=True))
    hops = graph_diameter(problem.num_images, np.asarray(plan.index["ip_a"]),
                          np.asarray(plan.index["ip_b"]))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        ba.solve(problem, refine=refine, gauge=gauge, options=opts, throw=False)
    its = [int(x) for x in re.findall(r"pcg its (\d+)", buf.getvalue())]
    row = {"shape": name, "spec": list(spec), "n_img": problem.num_images,
           "n_obs": problem.num_observations, "diameter_hops": hops, "solves": len(its),
           "mean_iterations": float(np.mean(its)) if its else None,
           "max_iterations": int(max(its)) if its else None}
    row["iterations_per_hop"] = (row["mean_iterations"] / hops
                                 if its and hops else None)
    print(f"  {name}: {problem.num_images} images, diameter {hops} hops, "
          f"{row['mean_iterations']:.1f} iterations per solve (max {row['max_iterations']}) "
          f"over {len(its)} solves", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    names = [*(n for n, (_, small) in SHAPES.items() if small and small[0] != "bal"), *GRIDS]
    ap.add_argument("--shapes", nargs="*", default=None, help=f"of {names}")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from jaxcal.ba import linear

    linear.PCG_DEBUG = True
    rows = []
    for name in args.shapes or names:
        spec = GRIDS.get(name) or SHAPES[name][1]
        rows.append(measure(name, spec, args.steps))
    ratios = [r["iterations_per_hop"] for r in rows if r["iterations_per_hop"]]
    fit = float(np.median(ratios)) if ratios else None
    out = {"meta": {"benchmark": "pcg_iterations"},
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "command": "python -m benchmarks.pcg_iterations " + " ".join(argv or sys.argv[1:]),
           "steps": args.steps, "iterations_per_hop_median": fit,
           "machine": {"platform": platform.platform(), "jax": jax.__version__}, "rows": rows}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"pcg-iterations-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"iterations per hop, median over {len(ratios)} shapes: {fit}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
