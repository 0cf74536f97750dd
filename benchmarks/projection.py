"""Projection throughput: jaxcal.camera.img_from_cam("OPENCV") under jit vs cv2.projectPoints on
the same 1,000,000 points, in the same run.

`python -m benchmarks.projection [--quick] [--points N] [--repeats R] [--out FILE]`
(or `python -m benchmarks --only projection`).

Both sides compute float64 pixels of camera-frame points (cv2 with rvec = tvec = 0, jaxcal
with its validity flag and non-finite guard). A warm-up call times jax compilation alone;
reported times are the minimum of the repeats, each ending in `jax.block_until_ready`.
Target (issue 2): jaxcal within 2x of OpenCV on CPU. Results: benchmarks/results/projection.json.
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
PARAMS = np.array([500.0, 505.0, 320.5, 240.25, -0.2, 0.05, 1e-3, -5e-4])


def _points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.6, 0.6, (n, 2))
    z = rng.uniform(1.0, 10.0, n)
    return np.column_stack([xy * z[:, None], z])


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.projection")
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="100,000 points, 3 repeats")
    ap.add_argument("--out", default=None,
                    help="result JSON (default benchmarks/results/projection[-quick].json)")
    args, _ = ap.parse_known_args(argv)
    n = 100_000 if args.quick else args.points
    repeats = 3 if args.quick else max(3, args.repeats)

    import jax

    jax.config.update("jax_enable_x64", True)
    import cv2

    from jaxcal.camera import img_from_cam

    X = _points(n)
    K = np.array([[PARAMS[0], 0, PARAMS[2]], [0, PARAMS[1], PARAMS[3]], [0, 0, 1.0]])
    dist = np.r_[PARAMS[4:], 0.0]
    zeros = np.zeros(3)

    project = jax.jit(lambda p, x: img_from_cam("OPENCV", p, x))
    X_dev, p_dev = jax.device_put(X), jax.device_put(PARAMS)
    t0 = time.perf_counter()
    jax.block_until_ready(project(p_dev, X_dev))
    compile_s = time.perf_counter() - t0
    jax_s = _best(lambda: jax.block_until_ready(project(p_dev, X_dev)), repeats)
    cv_s = _best(lambda: cv2.projectPoints(X, zeros, zeros, K, dist), repeats)

    uv, valid = project(p_dev, X_dev)
    ref, _ = cv2.projectPoints(X, zeros, zeros, K, dist)
    max_diff = float(np.abs(np.asarray(uv) - ref[:, 0]).max())

    result = {
        "benchmark": "projection",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device": str(jax.devices()[0]),
        "platform": platform.platform(),
        "cpu_count": __import__("os").cpu_count(),
        "jax": jax.__version__,
        "opencv": cv2.__version__,
        "dtype": "float64",
        "model": "OPENCV",
        "num_points": n,
        "repeats": repeats,
        "metrics": {
            "jaxcal_points_per_s": {"value": n / jax_s, "unit": "points/s", "better": "higher"},
            "cv2_points_per_s": {"value": n / cv_s, "unit": "points/s", "better": "higher"},
            "time_ratio_jaxcal_over_cv2": {"value": jax_s / cv_s, "unit": "1", "better": "lower",
                                           "target": 2.0, "tolerance": 0.5},
            "jaxcal_compile_s": {"value": compile_s, "unit": "s", "better": "lower"},
            "max_abs_diff_px": {"value": max_diff, "unit": "px", "better": "lower"},
        },
    }
    print(f"projection OPENCV, {n:,} points, float64, {result['device']}:")
    print(f"  jaxcal jit      {jax_s * 1e3:9.2f} ms  {n / jax_s:12.4g} points/s  (compile {compile_s:.2f} s)")
    print(f"  cv2.projectPoints {cv_s * 1e3:7.2f} ms  {n / cv_s:12.4g} points/s")
    print(f"  time ratio jaxcal / cv2 = {jax_s / cv_s:.2f} (target <= 2); max |diff| = {max_diff:.2e} px")
    default = RESULTS / ("projection-quick.json" if args.quick else "projection.json")
    out = Path(args.out) if args.out else default
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"  wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
