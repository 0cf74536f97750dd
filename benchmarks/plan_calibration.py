"""Calibration planning: predicted intrinsic sigmas (jaxcal.design.calibration_plan.predict, the
calibration adjustment's covariance at the planned poses) vs the spread of Monte Carlo
calibrations of the same poses (noise 0.2 px, each adjusted by jaxcal.ba.solve).

`python -m benchmarks.plan_calibration [--quick] [--trials 64]`
(or `python -m benchmarks --only plan_calibration`)

Plans (OPENCV 640x480, f 600 px, 9x6 chessboard of 25 mm, 0.4-0.8 m):
* default: the 22-pose guide pattern (centre, corners, edges; near and far; tilted 30-40 deg);
* fewer: every third pose of it (8 poses);
* no_tilt: the 22 positions with every tilt set to 0 (boards face the camera along the ray).
Target (issue 15): Monte Carlo sigma within 20 % of the predicted one, per parameter.
Writes benchmarks/results/plan_calibration-<date>.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.plan_calibration")
    ap.add_argument("--trials", type=int, default=64)
    ap.add_argument("--quick", action="store_true", help="16 trials")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)
    trials = 16 if args.quick else args.trials

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.design import calibration_plan as cp

    W, H, F, dist = 640, 480, 600.0, (0.4, 0.8)
    params = cp.camera_params(W, H, focal_px=F)
    board = cp.parse_target("chessboard:9x6:0.025")
    base = cp.default_poses(W, H, dist)
    variants = {"default": base, "fewer": base[::3],
                "no_tilt": [dataclasses.replace(p, tilt_x_deg=0.0, tilt_y_deg=0.0) for p in base]}
    rows = {}
    for name, poses in variants.items():
        t0 = time.perf_counter()
        plan = cp.make_plan("OPENCV", params, W, H, board, poses, noise_px=0.2)
        try:
            pred = cp.predict(plan)
        except ValueError as e:
            rows[name] = {"num_poses": plan.num_views, "error": str(e)}
            print(f"{name}: {e}")
            continue
        t_pred = time.perf_counter() - t0
        t0 = time.perf_counter()
        mc = cp.monte_carlo(plan, trials, seed=args.seed)
        t_mc = time.perf_counter() - t0
        ratio = mc["sigma"] / pred["sigma"]
        rows[name] = {
            "num_poses": plan.num_views, "names": pred["names"], "predicted_sigma": pred["sigma"].tolist(),
            "montecarlo_sigma": mc["sigma"].tolist(), "ratio": ratio.tolist(),
            "max_abs_ratio_minus_1": float(np.max(np.abs(ratio - 1))),
            "within_20_percent": bool(np.all(np.abs(ratio - 1) < 0.2)),
            "objective_image_rms_px": cp.objective_value(plan, pred["covariance"]),
            "predict_s": t_pred, "montecarlo_s": t_mc,
            "sampling_sd_of_ratio": 1 / np.sqrt(2 * (trials - 1)),
        }
    res = {"benchmark": "plan_calibration", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "machine": platform.platform(), "device": str(jax.devices()[0]), "jax": jax.__version__,
           "dtype": "float64", "camera": {"model": "OPENCV", "width": W, "height": H, "focal_px": F},
           "target": board.describe(), "distance_m": list(dist), "noise_px": 0.2, "trials": trials,
           "seed": args.seed, "plans": rows, "target_ratio_tolerance": 0.2,
           "metrics": {"max_abs_ratio_minus_1": {"unit": "1", "better": "lower", "tolerance": 0.1}}}
    out = Path(args.out) if args.out else RESULTS / f"plan_calibration-{datetime.date.today().isoformat()}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print("| plan | poses | image_rms px | " + " | ".join(f"{n} pred / MC" for n in ("fx", "cx", "k1", "k2"))
          + " | max abs(ratio-1) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        if "error" in r:
            print(f"| {name} | {r['num_poses']} | singular: {r['error']} |")
            continue
        cells = []
        for n in ("fx", "cx", "k1", "k2"):
            i = r["names"].index(n)
            cells.append(f"{r['predicted_sigma'][i]:.3g} / {r['montecarlo_sigma'][i]:.3g}")
        print(f"| {name} | {r['num_poses']} | {r['objective_image_rms_px']:.3f} | " + " | ".join(cells)
              + f" | {r['max_abs_ratio_minus_1']:.3f} |")
    print(f"{trials} trials per plan (sampling sd of a ratio ~{1 / np.sqrt(2 * (trials - 1)):.2f}) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
