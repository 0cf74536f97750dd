"""Network design (issue 15, items 1-2): `jaxcal.design.network_design.design_network` on the demo
block with weak control (examples/design.toml: 200 m x 200 m at 100 m, 4 corner GCPs, GNSS 3 m,
0.5 px, self-calibration), varying the oblique tilt and the flying height (stations held), with
the discrete choices nadir-only at 75 % / 80 % forward overlap (45 / 55 images) and obliques at
every 4th station (57 images; --max-images 57 rules out obliques at 80 %).

Measured: the gradient search (value + gradient evaluations) against the brute-force grid of the
same objective (16 x 16 per choice); the Monte Carlo check of the designed plan (32 simulated
flights); the predicted Z sigma of the best nadir plan over the best oblique plan at about the
same image count (target >= 4x), without and with a GSD limit (height <= 120 m: 3.3 cm GSD; the
nadir-only optimum otherwise sits at the 250 m bound). Targets: gradient within 2 % of the grid's
best with >= 10x fewer evaluations; realised Z RMSE within 20 % of the predicted sigma.

`python -m benchmarks.design [--trials 32] [--quick]` (or `python -m benchmarks --only design`);
writes benchmarks/results/design-<date>.json (and the design folder beside it with --keep).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import tempfile
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
CONFIG = Path(__file__).resolve().parent.parent / "examples" / "design.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.design")
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--quick", action="store_true", help="8 Monte Carlo trials, 8 x 8 grid")
    ap.add_argument("--out", default=None)
    ap.add_argument("--keep", default=None, metavar="DIR", help="also write the design folder here")
    args, _ = ap.parse_known_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.design.network_design import design_network

    trials = 8 if args.quick else args.trials
    grid = 8 if args.quick else None
    keep = Path(args.keep) if args.keep else Path(tempfile.mkdtemp()) / "design"
    runs = {}
    for label, bounds in (("unconstrained", None), ("gsd_limit_120m", "height_m=40:120")):
        print(f"== {label}")
        r = design_network(CONFIG, objective="z_sigma_rms", vary=("oblique_tilt_deg", "height_m"),
                           choices=["oblique_every=0,4", "forward_overlap=0.75,0.8"], max_images=57,
                           bounds=bounds, grid_points=grid, trials=trials, progress=print,
                           out=keep / label, overwrite=True)
        runs[label] = (bounds, _summary(r), r)
    res = {"benchmark": "design", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "machine": platform.platform(), "device": str(jax.devices()[0]), "jax": jax.__version__,
           "dtype": "float64", "config": str(CONFIG.name), "trials": trials,
           "runs": {k: {"bounds": b, "summary": sm, "design": {kk: vv for kk, vv in r.items() if kk != "choices"}}
                    for k, (b, sm, r) in runs.items()},
           "metrics": {"gradient_vs_grid": {"unit": "1", "better": "lower", "tolerance": 0.02}}}
    out = Path(args.out) if args.out else RESULTS / f"design-{datetime.date.today().isoformat()}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps({k: v[1] for k, v in runs.items()}, indent=2))
    print(f"-> {out} (design folders: {keep})")
    return 0


def _summary(r: dict) -> dict:
    by = {c["label"]: c for c in r["choices"]}
    nadir55 = by.get("oblique_every=0, forward_overlap=0.8")
    obl = by.get("oblique_every=4, forward_overlap=0.75")
    summary = {
        "gradient_value": r["optimised"]["value"], "grid_best_value": r["grid_baseline"]["best_value"],
        "gradient_vs_grid": r["gradient_vs_grid"], "gradient_evaluations": r["evaluations"],
        "grid_evaluations": r["grid_baseline"]["evaluations"], "evaluation_ratio": r["evaluation_ratio"],
        "target_within_2pct": r["gradient_vs_grid"] <= 0.02,
        "target_10x_fewer": (r["evaluation_ratio"] or 0) >= 10,
        "montecarlo_ratio": r["montecarlo"]["ratio"] if r["montecarlo"] else None,
        "target_montecarlo_20pct": r["montecarlo"]["within_20pct"] if r["montecarlo"] else None,
        "per_choice": {lab: {"images": c["num_images"], "optimised": c["optimised"],
                             "evaluations": c["evaluations"], "grid_best": c["grid"]["best_value"],
                             "grid_evaluations": c["grid"]["evaluations"],
                             "gradient_vs_grid": c["optimised"]["value"] / c["grid"]["best_value"] - 1}
                       for lab, c in by.items()},
    }
    if nadir55 and obl:
        summary["nadir_over_obliques_same_count"] = {
            "nadir_images": nadir55["num_images"], "oblique_images": obl["num_images"],
            "ratio_at_optima": nadir55["optimised"]["value"] / obl["optimised"]["value"],
            "ratio_at_initial_height_and_tilt": nadir55["initial"]["value"] / obl["initial"]["value"],
            "target_4x": nadir55["optimised"]["value"] / obl["optimised"]["value"] >= 4}
    return summary


if __name__ == "__main__":
    sys.exit(main())
