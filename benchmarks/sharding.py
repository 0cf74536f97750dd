"""Sharded solve: one simulated UAV block adjusted on 1 device and on N devices
(`SolveOptions(devices=N)`, jaxcal.ba.execution.sharded) in the same run; times, strong scaling
t_1 / t_N and the largest difference of the results.

`python -m benchmarks.sharding [--quick] [--devices N] [--simulate N] [--repeats R] [--out FILE]`

--devices: how many of JAX's devices to shard over (default: all it sees). --simulate N sets
XLA_FLAGS=--xla_force_host_platform_device_count=N before jax starts (N CPU devices on the
machine's cores: a correctness run; its times say nothing about scaling, since the simulated
devices share the same cores). Results: benchmarks/results/sharding[-quick].json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sharding")
    ap.add_argument("--quick", action="store_true", help="a ~60-image block")
    ap.add_argument("--devices", type=int, default=None)
    ap.add_argument("--simulate", type=int, default=None, help="N simulated CPU devices")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)
    if args.simulate:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={args.simulate}").strip()

    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from jaxcal import ba
    from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, simulate_block
    from jaxcal.sim._solve import make_refine
    from jaxcal.sim.dome import scenario_inputs
    from jaxcal.sim.montecarlo import trial_problems

    if args.quick:
        design = BlockDesign(width_m=240.0, length_m=200.0, height_m=100.0, num_tie_points=800)
    else:
        design = BlockDesign(width_m=400.0, length_m=400.0, height_m=80.0, num_tie_points=2500)
    sc = Scenario("sharding", design=design, noise=NoiseSpec(position_sigma_m=0.025), calibration="self")
    block = simulate_block(design)
    intr0, prior, names = scenario_inputs(sc, block, None)
    problem = trial_problems(block, sc, intr0, prior, 1)[0]
    n = args.devices or len(jax.devices())
    print(f"block: {block.summary()}; devices seen: {len(jax.devices())} "
          f"({jax.devices()[0].platform}); sharding over {n}", flush=True)
    rec = {"benchmark": "sharding", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "device": jax.devices()[0].device_kind, "platform": platform.platform(), "jax": jax.__version__,
           "devices_seen": len(jax.devices()), "devices": n, "simulated": bool(args.simulate),
           "n_img": block.num_images, "n_obs": block.num_observations}
    if n < 2:
        rec["status"] = "not measured: JAX sees one device (use --simulate N for a CPU correctness run)"
        print(rec["status"])
    else:
        results, times, firsts = {}, {}, {}
        for k in (1, n):
            opts = ba.SolveOptions(devices=k, covariance=False)
            t0 = time.perf_counter()
            results[k] = ba.solve(problem, refine=make_refine(names), gauge=ba.Gauge.controlled(), options=opts)
            firsts[k] = time.perf_counter() - t0
            ts = []
            for _ in range(max(1, args.repeats)):
                r = ba.solve(problem, refine=make_refine(names), gauge=ba.Gauge.controlled(), options=opts)
                ts.append(r.summary.solve_time_s)
            times[k] = min(ts)
            print(f"{k} device(s): solve {times[k]:.3f} s (first call {firsts[k]:.1f} s), "
                  f"{r.summary.brief()}", flush=True)
        a, b = results[1].problem, results[n].problem
        dev = max(float(np.max(np.abs(np.asarray(getattr(b, q)) - np.asarray(getattr(a, q)))
                               / (1 + np.abs(np.asarray(getattr(a, q))))))
                  for q in ("intrinsics", "quat_wxyz", "translation", "points"))
        rec.update(status="measured", solve_s={"1": times[1], str(n): times[n]},
                   first_call_s={"1": firsts[1], str(n): firsts[n]},
                   strong_scaling=times[1] / times[n], max_rel_dev=dev,
                   final_cost={"1": results[1].summary.final_cost, str(n): results[n].summary.final_cost},
                   iterations={"1": results[1].summary.iterations, str(n): results[n].summary.iterations})
        print(f"strong scaling t_1 / t_{n} = {times[1] / times[n]:.2f}; max |a - b| / (1 + |a|) = {dev:.1e}"
              + (" (simulated devices share the same cores: not a scaling figure)" if args.simulate else ""))
    out = Path(args.out) if args.out else RESULTS / f"sharding{'-quick' if args.quick else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rec, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
