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
RMS). The paper's own set-up (`--bridge` / `calibrate_axis(bridge=...)`: the axis relative to a
camera turning with the stage, tied to the watching camera by a large board at position 0,
noise 0.15 px, 8 positions, angles unknown): the angle between the axis and the mounted
camera's optical axis, adjusted jointly vs the paper's chain (circle fit + PCA in the watching
camera, carried over by the two PnP poses of the large board). Writes
benchmarks/results/turntable-<date>.json and .md.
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
    bridged = _bridged(trials)
    bridged_all = _bridged(trials, every_position=True)
    for b in (bridged, bridged_all):
        print(f"bridged (mounted camera, views at {'every position' if b['every_position'] else 'position 0'}): "
              f"angle error RMS adjusted {b['adjusted_rms_deg']:.5f} deg, chain {b['baseline_rms_deg']:.5f} deg, "
              f"mean sigma {b['mean_sigma_deg']:.5f} deg")
    date = datetime.date.today().isoformat()
    out = {"benchmark": "turntable", "bridged": bridged, "bridged_every_position": bridged_all, "date": date, "machine": platform.machine(),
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
    for b in (bridged, bridged_all):
        lines += ["", f"Paper's set-up (mounted camera, large board seen by it at "
                  f"{'every position' if b['every_position'] else 'position 0'}, {b['trials']} sessions, 0.15 px, "
                  f"angles unknown): RMS error of the axis-optical axis angle {b['adjusted_rms_deg']:.4f} deg "
                  f"adjusted jointly vs {b['baseline_rms_deg']:.4f} deg for circle fit + PCA carried over by "
                  f"PnP at position 0; mean posterior sigma of that angle {b['mean_sigma_deg']:.4f} deg "
                  f"(spread / sigma {b['spread_over_sigma']:.2f})."]
    lines += ["", f"Paper (Niu et al.): {PAPER_MSE_DEG} deg mean squared error of the "
              "axis-optical axis angle on held-out positions."]
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return 0


def _bridged(trials: int, every_position: bool = False) -> dict:
    """Monte Carlo of the two-camera set-up (sessions whose large board leaves an image are
    redrawn with the next seed); every_position: the mounted camera's large-board views at all
    8 positions instead of position 0 only."""
    import numpy as np

    from jaxcal.turntable.adjust import calibrate_axis, line_angle_deg
    from jaxcal.turntable.experiment import CALIB_IDX
    from jaxcal.turntable.simulate import simulate_bridged_session

    adj, base, sig, seed = [], [], [], 2000
    t0 = time.perf_counter()
    while len(adj) < trials:
        seed += 1
        try:
            b = simulate_bridged_session(seed, noise_px=0.15)
        except ValueError:
            continue
        w = b.watcher
        wl, ml = b.large_views()
        if every_position:
            ml = b.mounted_large_views(CALIB_IDX)
            if len(ml) < len(CALIB_IDX):
                continue
        m = calibrate_axis([w.corner_views()[k] for k in CALIB_IDX], w.calibration(), sigma_px=0.15,
                           bridge=(wl, ml, b.mounted_calibration())).mounted
        true = line_angle_deg(b.direction, [0.0, 0.0, 1.0])
        adj.append(m["angle_to_optical_axis_deg"] - true)
        base.append(m["baseline_circle_pca"]["angle_to_optical_axis_deg"] - true)
        sig.append(m["sigma_angle_to_optical_axis_deg"])
    adj, base, sig = np.array(adj), np.array(base), np.array(sig)
    return {"trials": trials, "noise_px": 0.15, "every_position": every_position, "adjusted_rms_deg": float(np.sqrt(np.mean(adj**2))),
            "baseline_rms_deg": float(np.sqrt(np.mean(base**2))), "mean_sigma_deg": float(sig.mean()),
            "spread_over_sigma": float(np.std(adj, ddof=1) / sig.mean()),
            "adjusted_better_fraction": float(np.mean(np.abs(adj) < np.abs(base))),
            "time_per_trial_s": (time.perf_counter() - t0) / trials}


if __name__ == "__main__":
    raise SystemExit(main())
