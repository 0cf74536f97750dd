"""Monte Carlo speed: a simulated 210-image UAV block x 32 noise trials, solved three ways in
the same run: a Python loop over the jitted `ba.make_core` solve (LM, the product's default
tolerances), `ba.batched.solve_batch` (every trial on one shared linearisation; the default
Monte Carlo method) and one vmapped LM solve (`--no-vmap` skips it: ~2 min of compile).

`python -m benchmarks.sim_montecarlo [--quick] [--trials N] [--repeats R] [--no-vmap] [--out FILE]`
(or `python -m benchmarks --only sim_montecarlo`).

Same inputs everywhere: self-calibration of f, c, k1-k3, p1, p2 with corner GCPs and RTK
positions, covariance off. First calls (compile + run) are reported apart; times are the
minimum over repeats, each ending in `jax.block_until_ready`. Accuracy: every trial is also
solved by a tightly converged LM (ftol = xtol = 1e-15, gtol = 1e-14, 200 steps; not timed);
the JSON gives the largest |a - b| / (1 + |b|) over all unknowns (intrinsics, poses, points)
of the batched and of the loop's result against it, the largest relative final-cost
difference, and for each of the three the largest distance to the trial's own minimum (the
full Gauss-Newton step from the result on the trial's own normal equations,
`ba.batched.gauss_newton_distance`, in the same norm): it says which of two results that
differ is the converged one. Results: benchmarks/results/sim_montecarlo[-quick].json.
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


def _rel(a, b):
    """max |a - b| / (1 + |b|) over the state arrays (the solvers' own step norm)."""
    return max(float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])) / (1.0 + np.abs(np.asarray(b[k])))))
               for k in ("intrinsics", "quat_wxyz", "translation", "points"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sim_montecarlo")
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="~60-image block, 8 trials, 1 repeat")
    ap.add_argument("--no-vmap", action="store_true", help="skip the vmapped LM (its compile is ~2 min)")
    ap.add_argument("--out", default=None)
    args, _ = ap.parse_known_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal import ba
    from jaxcal.ba.batched import gauss_newton_distance, solve_batch, take_trial
    from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, simulate_block
    from jaxcal.sim._solve import make_refine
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
    looped = jax.jit(core)
    print(f"block: {block.summary()}; {trials} trials", flush=True)

    t0 = time.perf_counter()
    outs_l = [jax.block_until_ready(looped(single[0]))]
    compile_loop = time.perf_counter() - t0
    t0 = time.perf_counter()
    out_b = solve_batch(core, vals, in_axes)
    compile_batched = time.perf_counter() - t0
    print(f"first calls (compile + run): loop {compile_loop:.1f} s, batched {compile_batched:.1f} s", flush=True)

    def loop():
        outs_l[:] = [jax.block_until_ready(looped(v)) for v in single]

    t_loop = _best(loop, repeats)
    t_batched = _best(lambda: solve_batch(core, vals, in_axes), repeats)
    print(f"loop {t_loop:.2f} s ({t_loop / trials:.3f} s/trial), batched {t_batched:.2f} s: "
          f"loop/batched = {t_loop / t_batched:.2f}; {out_b['num_fallback']} fallback", flush=True)

    metrics = {
        "loop_s": {"value": t_loop, "unit": "s", "better": "lower", "tolerance": 0.5},
        "batched_s": {"value": t_batched, "unit": "s", "better": "lower", "tolerance": 0.5},
        "loop_over_batched": {"value": t_loop / t_batched, "unit": "ratio", "better": "higher", "tolerance": 0.5},
        "loop_first_call_s": {"value": compile_loop, "unit": "s", "better": "lower", "tolerance": 1.0},
        "batched_first_call_s": {"value": compile_batched, "unit": "s", "better": "lower", "tolerance": 1.0},
    }
    extra = {}
    if not args.no_vmap:
        batched = vmapped(core, in_axes)
        t0 = time.perf_counter()
        out_v = jax.block_until_ready(batched(vals))
        compile_vmap = time.perf_counter() - t0
        t_vmap = _best(lambda: jax.block_until_ready(batched(vals)), repeats)
        print(f"vmap {t_vmap:.2f} s (first call {compile_vmap:.1f} s): loop/vmap = {t_loop / t_vmap:.2f}", flush=True)
        metrics.update(vmap_s={"value": t_vmap, "unit": "s", "better": "lower", "tolerance": 0.5},
                       loop_over_vmap={"value": t_loop / t_vmap, "unit": "ratio", "better": "higher", "tolerance": 0.5},
                       vmap_first_call_s={"value": compile_vmap, "unit": "s", "better": "lower", "tolerance": 1.0})
        extra["num_steps_vmap"] = np.asarray(out_v["num_steps"]).tolist()

    tight_opts = ba.SolveOptions(covariance=False, ftol=1e-15, xtol=1e-15, gtol=1e-14, max_steps=200)
    tight = ba.make_core(problems[0], make_refine(names), ba.Gauge.controlled(), tight_opts)
    dev_b, dev_l, dcost_b, tight_steps = [], [], [], []
    dist = {"batched": [], "loop": [], "tight_lm": []}
    for k, p in enumerate(problems):
        ref = jax.tree_util.tree_map(np.asarray, tight(tight.values(p)))
        tight_steps.append(int(ref["num_steps"]))
        trial_b = {key: out_b[key][k] for key in ("intrinsics", "quat_wxyz", "translation", "points")}
        dev_b.append(_rel(trial_b, ref))
        dev_l.append(_rel(outs_l[k], ref))
        dcost_b.append(abs(float(out_b["final_cost"][k]) - float(ref["final_cost"])) / float(ref["final_cost"]))
        d_k = take_trial(vals, in_axes, k)
        for name, state in (("batched", trial_b), ("loop", outs_l[k]), ("tight_lm", ref)):
            dist[name].append(gauss_newton_distance(core, d_k, state))
    print(f"vs a tightly converged LM: batched max rel dev {max(dev_b):.2e} (cost {max(dcost_b):.1e}); "
          f"loop at default tolerances {max(dev_l):.2e}", flush=True)
    print("distance to each trial's minimum (Gauss-Newton step), max over trials: "
          + ", ".join(f"{k} {max(v):.1e}" for k, v in dist.items()), flush=True)
    res = {
        "benchmark": "sim_montecarlo", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
        "device": jax.devices()[0].device_kind, "platform": platform.platform(), "jax": jax.__version__,
        "dtype": "float64", "n_img": block.num_images, "n_pt": block.num_points, "n_obs": block.num_observations,
        "trials": trials, "repeats": repeats, "metrics": metrics,
        "batched_num_fallback": int(out_b["num_fallback"]),
        "batched_num_steps": np.asarray(out_b["num_steps"]).tolist(),
        "batched_reference_lm_steps": int(out_b["reference_steps"]),
        "loop_num_steps": [int(o["num_steps"]) for o in outs_l],
        "tight_lm_num_steps": tight_steps,
        "max_rel_dev_batched_vs_tight_lm": max(dev_b),
        "max_rel_dev_loop_vs_tight_lm": max(dev_l),
        "max_rel_cost_dev_batched_vs_tight_lm": max(dcost_b),
        "max_gauss_newton_distance": {k: max(v) for k, v in dist.items()},
        **extra,
    }
    out = Path(args.out) if args.out else RESULTS / f"sim_montecarlo{'-quick' if args.quick else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
