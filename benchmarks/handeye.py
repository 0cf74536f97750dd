"""Hand-eye calibration: the adjustment (jaxcal.handeye.calibrate_handeye) vs OpenCV's five
closed forms (cv2.calibrateHandEye) over a Monte Carlo on simulated stations, in the same run.

`python -m benchmarks --only handeye [--quick] [--trials 50] [--stations 12]`
(also `python -m benchmarks.handeye`).

Session (jaxcal.handeye.simulate): OPENCV camera 1280x960 (fx 820), 9x6 board (25 mm) at
0.35-0.6 m, tilts up to 40 deg, random rolls; 12 stations; corner noise 0.5 px, robot noise
0.1 mm / 0.01 deg per axis (the issue's figures). One geometry per set-up (eye in hand, eye to
hand), `--trials` noise draws each. Reported per set-up: mean rotation (deg) and translation
(m) error of X for the adjustment and each closed form, ratios adjustment / best closed form
(issue target <= 0.5), posterior sigma over the Monte Carlo RMS error per component and per
block (target within 20 %), and times per trial (the first includes compiling; later ones
reuse the compiled solve: same shapes). Closed forms take the per-view resections the
adjustment starts from.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks --only handeye")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--stations", type=int, default=12)
    ap.add_argument("--quick", action="store_true", help="8 trials, eye in hand only")
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)
    trials = 8 if args.quick else args.trials

    import jax

    jax.config.update("jax_enable_x64", True)
    import cv2

    from jaxcal.handeye.montecarlo import monte_carlo, summarize

    modes = (False,) if args.quick else (False, True)
    rows = {}
    for e2h in modes:
        name = "eye_to_hand" if e2h else "eye_in_hand"
        mc = monte_carlo(trials, args.stations, truth_seed=2, eye_to_hand=e2h)
        rows[name] = summarize(mc)
    res = {"benchmark": "handeye", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "machine": platform.platform(), "device": str(jax.devices()[0]), "jax": jax.__version__,
           "opencv": cv2.__version__, "dtype": "float64", "load_avg_1min": os.getloadavg()[0],
           "sizes": {"n_img": args.stations + 2, "n_pt": 54, "n_obs": 54 * args.stations},
           "trials": trials, "noise": {"corner_px": 0.5, "robot_deg": 0.01, "robot_m": 1e-4},
           "results": rows,
           "targets": {"ratio_rot": 0.5, "ratio_trans": 0.5, "sigma_over_spread": [0.8, 1.2]},
           "metrics": {"ratio_rot": {"unit": "1", "better": "lower", "tolerance": 0.1},
                       "ratio_trans": {"unit": "1", "better": "lower", "tolerance": 0.1},
                       "median_time_s": {"unit": "s", "better": "lower", "tolerance": 0.5}}}
    out = Path(args.out) if args.out else RESULTS / f"handeye-{datetime.date.today().isoformat()}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    for name, r in rows.items():
        print(f"## {name}: {r['num_trials']} trials, {args.stations} stations "
              f"(all converged: {r['all_converged']})")
        print("| method | mean rotation error of X (deg) | mean translation error of X (mm) |")
        print("| --- | --- | --- |")
        print(f"| adjustment | {r['ours_mean_rot_deg']:.4f} | {r['ours_mean_trans_m'] * 1000:.4f} |")
        for m in r["closed_mean_rot_deg"]:
            print(f"| {m} | {r['closed_mean_rot_deg'][m]:.4f} | {r['closed_mean_trans_m'][m] * 1000:.4f} |")
        print(f"ratio to best closed form: rotation {r['ratio_rot']:.3f} ({r['best_closed_rot']}), "
              f"translation {r['ratio_trans']:.3f} ({r['best_closed_trans']}); target <= 0.5")
        print("sigma / MC spread per block: " + ", ".join(f"{k} {v:.3f}" for k, v in
                                                           r["sigma_over_spread_blocks"].items()))
        print(f"time per trial: first {r['first_time_s']:.1f} s (compile), median {r['median_time_s']:.2f} s")
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
