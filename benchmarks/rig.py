"""Stereo rig refinement speed: jaxcal's joint rig adjustment (`jaxcal.rig.adjust.adjust_rig`,
one `jaxcal.ba.solve` with the rig term) vs cv2.stereoCalibrate on the same simulated corners,
in the same run.

`python -m benchmarks.rig [--quick] [--frames 20] [--repeats 3]`

Session: two OPENCV cameras 1280x720 (fx ~800), 12 cm baseline, 9x6 board, 20 frames seen by
both cameras, 0.3 px noise. Both refine intrinsics jointly (cv2: CALIB_USE_INTRINSIC_GUESS |
CALIB_FIX_K3, the same 8-parameter model) from the same intrinsic guess; jaxcal starts its
extrinsics and board poses 2 mrad / 2 mm off the truth, cv2 computes its own start (a few ms).
jaxcal is timed after one warm-up call that compiles, covariance off (cv2 computes none) and
on; times are the minimum of the repeats (wall clock of the whole call). Target (issue 12):
jaxcal <= 2x cv2.stereoCalibrate.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
K_TRUE = np.array([[800.0, 805.0, 640.0, 360.0, -0.10, 0.05, 0.001, -0.0005],
                   [790.0, 792.0, 650.0, 350.0, -0.12, 0.06, -0.001, 0.0005]])
SIZE = (1280, 720)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.rig")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="2 repeats")
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)
    repeats = 2 if args.quick else args.repeats

    import jax

    jax.config.update("jax_enable_x64", True)
    import cv2

    from jaxcal.calib import Board
    from jaxcal.rig.adjust import adjust_rig
    from jaxcal.rig.synthetic import simulate_rig, stereo_extrinsics

    sim = simulate_rig("OPENCV", K_TRUE, [SIZE, SIZE], stereo_extrinsics(seed=0), Board(),
                       num_frames=args.frames, seed=4, noise_px=0.3, min_points=54)
    sim.obs.pixels = sim.obs.pixels.astype(np.float32).astype(np.float64)
    K0 = K_TRUE * np.array([1.01, 0.99, 1.0, 1.0, 0.9, 1.1, 1.0, 1.0]) + np.array([0, 0, 3, -2, 0, 0, 0, 0])
    rng = np.random.default_rng(5)

    def jitter(R, t):
        dR = np.stack([cv2.Rodrigues(rng.normal(0, 2e-3, 3))[0] for _ in range(len(R))])
        return dR @ R, t + rng.normal(0, 2e-3, t.shape)

    Rs, ts = jitter(sim.sensor_from_rig_R, sim.sensor_from_rig_t)
    Rs[0], ts[0] = np.eye(3), np.zeros(3)
    frames = jitter(sim.rig_from_board_R, sim.rig_from_board_t)
    rows = {}
    for cov in (False, True):
        t0 = time.perf_counter()
        sol, res = adjust_rig("OPENCV", K0, (Rs, ts), frames, sim.obs, covariance=cov)
        warm_s = time.perf_counter() - t0
        compile_s = res.summary.compile_time_s
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            sol, res = adjust_rig("OPENCV", K0, (Rs, ts), frames, sim.obs, covariance=cov)
            runs.append({"wall_s": time.perf_counter() - t0, "solve_s": res.summary.solve_time_s,
                         "iterations": res.summary.iterations, "termination": res.summary.termination})
        best = min(runs, key=lambda x: x["wall_s"])
        rows["covariance" if cov else "no_covariance"] = {
            **best, "warmup_wall_s": warm_s, "compile_s": compile_s, "rms_px": sol.rms_px,
            "T": sol.sensor_from_rig_t[1].tolist(), "runs": runs}
    o = sim.obs
    F = args.frames
    obj = [o.points[(o.camera == 0) & (o.frame == f)].astype(np.float32) for f in range(F)]
    q = [[o.pixels[(o.camera == c) & (o.frame == f)].astype(np.float32).reshape(-1, 1, 2) for f in range(F)]
         for c in (0, 1)]

    def cvk(k):
        return np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]]), np.array([*k[4:8], 0.0])

    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    cv_runs = []
    for _ in range(repeats):
        (K1, D1), (K2, D2) = cvk(K0[0]), cvk(K0[1])
        t0 = time.perf_counter()
        out = cv2.stereoCalibrate(obj, q[0], q[1], K1, D1, K2, D2, SIZE,
                                  flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3, criteria=crit)
        cv_runs.append(time.perf_counter() - t0)
    cv = {"wall_s": min(cv_runs), "rms_px": out[0], "T": out[6].ravel().tolist(), "runs": cv_runs}
    ratio = rows["no_covariance"]["wall_s"] / cv["wall_s"]
    res = {"benchmark": "rig", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "machine": platform.platform(), "device": str(jax.devices()[0]), "jax": jax.__version__,
           "opencv": cv2.__version__, "dtype": "float64", "load_avg_1min": os.getloadavg()[0],
           "cpu_count": os.cpu_count(),
           "sizes": {"n_cam": 2, "n_frames": F, "n_obs": len(o)}, "repeats": repeats,
           "jaxcal": rows, "cv2": cv, "ratio_over_cv2": ratio,
           "ratio_with_covariance_over_cv2": rows["covariance"]["wall_s"] / cv["wall_s"],
           "target_ratio": 2.0, "meets_target": ratio <= 2.0,
           "metrics": {"ratio_over_cv2": {"unit": "1", "better": "lower", "tolerance": 0.5}}}
    out_path = Path(args.out) if args.out else RESULTS / f"rig-{datetime.date.today().isoformat()}.json"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(res, indent=2) + "\n")
    print(f"| 2 cameras x {F} frames, {len(o)} corners | wall s (min of {repeats}) | compile s | iterations | RMS px |")
    print("| --- | --- | --- | --- | --- |")
    for k, r in rows.items():
        print(f"| jaxcal adjust_rig ({k}) | {r['wall_s']:.3f} | {r['compile_s']:.1f} | {r['iterations']} | {r['rms_px']:.6f} |")
    print(f"| cv2.stereoCalibrate | {cv['wall_s']:.3f} | - | - | {cv['rms_px']:.6f} |")
    print(f"ratio jaxcal/cv2 {ratio:.2f} (target <= 2: {res['meets_target']}); load {res['load_avg_1min']:.1f}")
    print(f"-> {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
