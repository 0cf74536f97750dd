"""Checkerboard refinement speed: jaxcal (jaxcal.ba.solve, and the calib module's dense LM) vs
cv2.calibrateCamera on the same simulated detections, in the same run.

`python -m benchmarks --only calib [--quick] [--views 30] [--repeats 3]`

Session: OPENCV camera 640x480 (fx 540, k1 -0.28 ...), 9x6 board, 30 views, 0.3 px noise.
jaxcal times the refinement alone (after one warm-up call that compiles), starting from the
same Zhang + PnP initialisation every repeat; cv2.calibrateCamera (CALIB_FIX_K3, the same
model) includes its own initialisation, which is a few ms. Times are the minimum of the
repeats. Target (issue 6): jaxcal refinement < 5 s after compile.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
TRUE = np.array([540.0, 538.0, 330.0, 242.0, -0.28, 0.07, 0.0015, -0.0005])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks --only calib")
    ap.add_argument("--views", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="2 repeats")
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)
    repeats = 2 if args.quick else args.repeats

    import jax

    jax.config.update("jax_enable_x64", True)
    import cv2

    from jaxcal.calib import Board
    from jaxcal.calib._refine import refine
    from jaxcal.calib.calibrate import _stack, initialise
    from jaxcal.calib.synthetic import simulate_session

    board = Board()
    views = simulate_session("OPENCV", TRUE, 640, 480, board, num_views=args.views, noise_px=0.3, seed=5)
    obj, pix, img = _stack(views)
    t0 = time.perf_counter()
    p0, R0, T0 = initialise("OPENCV", views, 640, 480)
    init_s = time.perf_counter() - t0
    rows = {}
    for engine in ("ba", "dense"):
        t0 = time.perf_counter()
        warm = refine(engine, "OPENCV", p0, R0, T0, obj, img, pix, covariance=True, size=(640, 480))
        warm_s = time.perf_counter() - t0
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = refine(engine, "OPENCV", p0, R0, T0, obj, img, pix, covariance=True, size=(640, 480))
            runs.append({"wall_s": time.perf_counter() - t0, "solve_s": r.solve_time_s,
                         "iterations": r.iterations, "termination": r.termination})
        best = min(runs, key=lambda x: x["wall_s"])
        rows[engine] = {**best, "warmup_wall_s": warm_s, "compile_s": warm.compile_time_s,
                        "rms_px": float(np.sqrt(np.sum(r.residuals ** 2) / len(r.residuals))),
                        "params": r.params.tolist(), "runs": runs}
    o = [v.object_points.astype(np.float32) for v in views]
    q = [v.pixels.astype(np.float32).reshape(-1, 1, 2) for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    cv_runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rms, K, dist, _, _, sd, _, _ = cv2.calibrateCameraExtended(o, q, (640, 480), None, None,
                                                                   flags=cv2.CALIB_FIX_K3, criteria=crit)
        cv_runs.append(time.perf_counter() - t0)
    cv = {"wall_s": min(cv_runs), "rms_px": rms, "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2],
          "cy": K[1, 2], "dist": dist.ravel()[:4].tolist(), "runs": cv_runs}
    res = {"benchmark": "calib", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "machine": platform.platform(), "device": str(jax.devices()[0]), "jax": jax.__version__,
           "opencv": cv2.__version__, "dtype": "float64",
           "sizes": {"n_img": args.views, "n_pt": 54, "n_obs": len(pix)}, "repeats": repeats,
           "init_s": init_s, "jaxcal": rows, "cv2": cv,
           "ratio_ba_over_cv2": rows["ba"]["wall_s"] / cv["wall_s"],
           "ratio_dense_over_cv2": rows["dense"]["wall_s"] / cv["wall_s"],
           "fx_rel_diff_ba_vs_cv2": abs(rows["ba"]["params"][0] / cv["fx"] - 1),
           "target_s": 5.0, "meets_target": rows["ba"]["wall_s"] < 5.0,
           "metrics": {"wall_s": {"unit": "s", "better": "lower", "tolerance": 0.5},
                       "ratio_ba_over_cv2": {"unit": "1", "better": "lower", "tolerance": 0.5}}}
    out = Path(args.out) if args.out else RESULTS / f"calib-{datetime.date.today().isoformat()}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"| {args.views} views x 54 corners | wall s (min of {repeats}) | compile s | iterations | RMS px |")
    print("| --- | --- | --- | --- | --- |")
    for k, r in rows.items():
        print(f"| jaxcal {k} | {r['wall_s']:.3f} | {r['compile_s']:.1f} | {r['iterations']} | {r['rms_px']:.4f} |")
    print(f"| cv2.calibrateCameraExtended | {cv['wall_s']:.3f} | - | - | {cv['rms_px']:.4f} |")
    print(f"ratio ba/cv2 {res['ratio_ba_over_cv2']:.1f}, dense/cv2 {res['ratio_dense_over_cv2']:.1f}; "
          f"fx rel diff {res['fx_rel_diff_ba_vs_cv2']:.1e}; target < 5 s: {res['meets_target']}")
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
