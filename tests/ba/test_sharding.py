"""The solve sharded over 4 simulated CPU devices (jaxcal.ba.execution.sharded) equals the one-device
solve to 1e-10 (|a - b| / (1 + |b|) over every unknown; relative final cost) with the dense
Cholesky; the observations really are split (each device holds a quarter) and the compiled
solve reduces across devices (all-reduce). XLA's device count is fixed when jax starts, so the
comparison runs in a fresh interpreter with XLA_FLAGS set. (PCG's inexact steps turn the
reordered sums' rounding into 1e-7..1e-6 differences of where LM stops, as on one device
between builds; both stops meet the tolerances: not compared here.)"""

import json
import os
import subprocess
import sys

SCRIPT = r'''
import json, os, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from jaxcal import ba
from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, simulate_block
from jaxcal.sim.dome import scenario_inputs
from jaxcal.sim.montecarlo import trial_problems
from jaxcal.sim._solve import make_refine
design = BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=300, check_per_side=4)
sc = Scenario("s", design=design, noise=NoiseSpec(position_sigma_m=0.025), calibration="self")
block = simulate_block(design)
intr0, prior, names = scenario_inputs(sc, block, None)
p = trial_problems(block, sc, intr0, prior, 1)[0]
# drop the last observation: n_obs (a multiple of 4 here) then needs the padding
import dataclasses
sig = None if p.obs_sigma_px is None else p.obs_sigma_px[:-1]
p = dataclasses.replace(p, obs_pixels=p.obs_pixels[:-1], obs_image=p.obs_image[:-1],
                        obs_point=p.obs_point[:-1], obs_sigma_px=sig)
out = {"devices": len(jax.devices()), "n_obs": int(len(p.obs_pixels))}
for lin in sys.argv[1].split(","):
    r = {}
    for n in (1, 4):
        res = ba.solve(p, refine=make_refine(names), gauge=ba.Gauge.controlled(),
                       options=ba.SolveOptions(devices=n, linear_solver=lin, covariance=False))
        r[n] = res
    a, b = r[1].problem, r[4].problem
    dev = max(float(np.max(np.abs(np.asarray(getattr(b, k)) - np.asarray(getattr(a, k)))
                            / (1 + np.abs(np.asarray(getattr(a, k))))))
              for k in ("intrinsics", "quat_wxyz", "translation", "points"))
    out[lin] = {"dev": dev, "cost": [r[1].summary.final_cost, r[4].summary.final_cost],
                "steps": [r[1].summary.iterations, r[4].summary.iterations],
                "termination": [r[1].summary.termination, r[4].summary.termination]}
from jaxcal.ba.adjustment import problem_data
from jaxcal.runtime.executables import executables
from jaxcal.ba.plan import analyze
from jaxcal.ba.execution.sharded import shard
plan = analyze(p, make_refine(names), ba.Gauge.controlled(), ba.SolveOptions(devices=4))
st4, d4 = shard(plan.structure, problem_data(plan, p), 4)
# the executable the 4-device solve ran (the one-executable loop, compiled for the padded
# structure)
exe = executables("solve", st4)
out["all_reduce"] = exe[0].as_text().count("all-reduce(") if len(exe) == 1 else -1
out["shard_rows"] = [int(s.data.shape[0]) for s in d4.reprojection.pixels.addressable_shards]
out["n_obs_padded"] = st4.n_obs
print("RESULT " + json.dumps(out))
'''


def _run(solvers):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, solvers], env=env, capture_output=True,
                          text=True, timeout=600)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and line, proc.stderr[-3000:]
    return json.loads(line[-1][7:])


def _check(out, lin):
    r = out[lin]
    assert r["termination"][0] == r["termination"][1] == "converged"
    assert r["dev"] < 1e-10, r
    assert abs(r["cost"][1] - r["cost"][0]) <= 1e-10 * r["cost"][0]


def test_four_device_dense_solve_equals_one_device():
    out = _run("dense_cholesky")
    assert out["devices"] == 4 and out["n_obs"] % 4  # the padding path is exercised
    assert out["n_obs_padded"] == out["n_obs"] + (-out["n_obs"]) % 4
    assert out["shard_rows"] == [out["n_obs_padded"] // 4] * 4
    assert out["all_reduce"] > 0
    _check(out, "dense_cholesky")
