"""Rotation-axis calibration: the constrained adjustment (jaxcal.turntable.calibrate_axis) vs
Niu et al.'s circle fit + PCA on the same corners, on rendered sessions like the paper's.

`python -m benchmarks.turntable [--trials 30] [--quick]` (or `python -m benchmarks --only turntable`)

Session (jaxcal.turntable.simulate): 1280 x 1024 px camera, focal 3200 px (16 mm lens, 5 um
pixels), a 9 x 7-corner board (96 x 72 mm) at ~0.7 m, 24 positions 15 deg apart; 8 used
(every third), 16 held out; encoder angles with 0.005 deg noise (prior sigma 0.01 deg). Per
configuration (corner noise 0.1 / 0.2 px with encoder angles, 0.15 px without) and method:
RMS over trials of the axis-to-optical-axis angle error against the truth (the paper's
figure: 0.027 deg mean squared error on its held-out positions), the direction and point
errors, and the held-out positions predicted from the axis (board rotation error, corner
RMS). Writes benchmarks/results/turntable-<date>.json and .md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
PAPER_MSE_DEG = 0.027
CONFIGS = (("noise 0.1 px, encoder", 0.1, True), ("noise 0.2 px, encoder", 0.2, True),
           ("noise 0.15 px, angles unknown", 0.15, False))
METRICS = (("optical_axis_angle_error_deg", "axis-optical axis angle error (deg)"),
           ("direction_error_deg", "direction error (deg)"),
           ("point_error_m", "point error (m)"),
           ("heldout_rotation_rms_deg", "held-out board rotation (deg)"),
           ("heldout_rms_px", "held-out corner RMS (px)"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.turntable")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="5 trials")
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)
    trials = 5 if args.quick else args.trials

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxcal.turntable.experiment import run_trial, summarize

    t0 = time.perf_counter()
    run_trial(0)  # warm-up: compiles the adjustment once (every trial has the same shapes)
    compile_s = time.perf_counter() - t0
    configs = []
    for label, noise, use_angles in CONFIGS:
        t0 = time.perf_counter()
        tr = [run_trial(1000 + i, noise_px=noise, use_angles=use_angles) for i in range(trials)]
        s = summarize(tr)
        s.update(label=label, noise_px=noise, encoder=use_angles, trials=trials,
                 time_per_trial_s=(time.perf_counter() - t0) / trials,
                 adjusted_better_fraction=float(np.mean(
                     [t["adjusted"]["optical_axis_angle_error_deg"] <
                      t["baseline"]["optical_axis_angle_error_deg"] for t in tr])))
        configs.append(s)
        print(f"{label}: axis-optical axis angle error RMS adjusted "
              f"{s['adjusted']['optical_axis_angle_error_deg']['rms']:.5f} deg, baseline "
              f"{s['baseline']['optical_axis_angle_error_deg']['rms']:.5f} deg (paper {PAPER_MSE_DEG})")
    date = datetime.date.today().isoformat()
    out = {"benchmark": "turntable", "date": date, "machine": platform.machine(),
           "python": platform.python_version(), "jax": jax.__version__, "dtype": "float64",
           "num_positions": 24, "num_used": 8, "num_heldout": 16, "num_corners": 63,
           "paper_mse_deg": PAPER_MSE_DEG, "warmup_compile_and_run_s": compile_s,
           "metrics_unit_better": {k: "lower" for k, _ in METRICS}, "configs": configs}
    path = Path(args.out) if args.out else RESULTS / f"turntable-{date}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    lines = [f"# Turntable axis: adjustment vs circle fit + PCA ({date}, {trials} trials each, RMS over trials)",
             "", "| configuration | metric | adjusted | baseline |", "| --- | --- | --- | --- |"]
    for c in configs:
        for key, name in METRICS:
            lines.append(f"| {c['label']} | {name} | {c['adjusted'][key]['rms']:.3g} | "
                         f"{c['baseline'][key]['rms']:.3g} |")
        lines.append(f"| {c['label']} | posterior sigma of the direction (deg, mean) | "
                     f"{c['mean_sigma_direction_deg']:.3g} | - |")
    lines += ["", f"Paper (Niu et al.): {PAPER_MSE_DEG} deg mean squared error of the "
              "axis-optical axis angle on held-out positions."]
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
