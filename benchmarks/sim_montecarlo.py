"""Monte Carlo speed: a simulated 200-image UAV block x 32 noise trials, solved as one
vmapped `ba.make_core` call vs a Python loop over the same jitted core, in the same run.

`python -m benchmarks.sim_montecarlo [--quick] [--trials N] [--repeats R] [--out FILE]`
(or `python -m benchmarks --only sim_montecarlo`).

Both sides run the identical solves (same core, same inputs: self-calibration of f, c,
k1-k3, p1, p2 with corner GCPs and RTK positions; covariance off); early termination is on,
so the vmapped solve runs until its slowest trial has converged. Warm-up calls time the
compilation alone; reported times are the minimum over repeats, each ending in
`jax.block_until_ready`. Results: benchmarks/results/sim_montecarlo[-quick].json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def _best(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sim_montecarlo")
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="~60-image block, 8 trials, 1 repeat")
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, simulate_block
    from jaxcal.sim.dome import scenario_inputs
    from jaxcal.sim.montecarlo import batch_values, make_core, trial_problems, vmapped

    if args.quick:
        design = BlockDesign(width_m=240.0, length_m=200.0, height_m=100.0, num_tie_points=800)
        trials, repeats = min(args.trials, 8), 1
    else:  # 21 stations x 10 lines at 80 m: 210 images
        design = BlockDesign(width_m=400.0, length_m=400.0, height_m=80.0, num_tie_points=2500)
        trials, repeats = args.trials, max(1, args.repeats)
    sc = Scenario("bench", design=design, noise=NoiseSpec(position_sigma_m=0.025), calibration="self")
    block = simulate_block(design)
    intr0, prior, names = scenario_inputs(sc, block, None)
    problems = trial_problems(block, sc, intr0, prior, trials)
    core = make_core(problems[0], names)
    vals, in_axes = batch_values(core, problems)
    single = [core.values(p) for p in problems]
    batched = vmapped(core, in_axes)
    looped = jax.jit(core)
    print(f"block: {block.summary()}; {trials} trials", flush=True)

    t0 = time.perf_counter()
    out_v = jax.block_until_ready(batched(vals))
    compile_vmap = time.perf_counter() - t0
    t0 = time.perf_counter()
    outs_l = [jax.block_until_ready(looped(single[0]))]
    compile_loop = time.perf_counter() - t0
    print(f"first calls (compile + run): vmap {compile_vmap:.1f} s, loop {compile_loop:.1f} s", flush=True)

    t_vmap = _best(lambda: jax.block_until_ready(batched(vals)), repeats)

    def loop():
        res = [jax.block_until_ready(looped(v)) for v in single]
        outs_l[:] = res

    t_loop = _best(loop, repeats)
    diff = float(np.max(np.abs(np.asarray(out_v["intrinsics"])[:, 0] - np.stack([np.asarray(o["intrinsics"])[0] for o in outs_l]))))
    steps_v = np.asarray(out_v["num_steps"]).tolist()
    res = {
        "benchmark": "sim_montecarlo", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
        "device": jax.devices()[0].device_kind, "platform": platform.platform(), "jax": jax.__version__,
        "dtype": "float64", "n_img": block.num_images, "n_pt": block.num_points, "n_obs": block.num_observations,
        "trials": trials, "repeats": repeats,
        "metrics": {
            "vmap_s": {"value": t_vmap, "unit": "s", "better": "lower", "tolerance": 0.5},
            "loop_s": {"value": t_loop, "unit": "s", "better": "lower", "tolerance": 0.5},
            "loop_over_vmap": {"value": t_loop / t_vmap, "unit": "ratio", "better": "higher", "tolerance": 0.5},
            "vmap_first_call_s": {"value": compile_vmap, "unit": "s", "better": "lower", "tolerance": 1.0},
            "loop_first_call_s": {"value": compile_loop, "unit": "s", "better": "lower", "tolerance": 1.0},
        },
        "max_abs_intrinsics_diff_vmap_vs_loop": diff, "num_steps_vmap": steps_v,
    }
    print(f"vmap {t_vmap:.2f} s, loop {t_loop:.2f} s ({t_loop / trials:.2f} s/trial): loop/vmap = "
          f"{t_loop / t_vmap:.2f}; max |intrinsics diff| {diff:.2e}")
    out = Path(args.out) if args.out else RESULTS / f"sim_montecarlo{'-quick' if args.quick else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
