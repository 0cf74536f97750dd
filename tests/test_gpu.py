"""The GPU subset: runs where JAX sees a GPU (skipped elsewhere). The same float64 solve and
the same batched Monte Carlo on the GPU and on the CPU agree to 1e-9 (|a - b| / (1 + |b|) over
every unknown), and the solve really ran on the GPU (its outputs live there)."""

import jax
import numpy as np
import pytest

HAS_GPU = any(d.platform == "gpu" for d in jax.devices())
pytestmark = pytest.mark.skipif(not HAS_GPU, reason="no GPU: this subset runs where JAX sees one")

KEYS = ("intrinsics", "quat_wxyz", "translation", "points")


def _problem(trials):
    from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, simulate_block
    from jaxcal.sim.dome import scenario_inputs
    from jaxcal.sim.montecarlo import trial_problems

    design = BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=300, check_per_side=4)
    sc = Scenario("gpu", design=design, noise=NoiseSpec(position_sigma_m=0.025), calibration="self")
    block = simulate_block(design)
    intr0, prior, names = scenario_inputs(sc, block, None)
    return trial_problems(block, sc, intr0, prior, trials), names


def _rel(a, b):
    return max(float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])) / (1.0 + np.abs(np.asarray(b[k])))))
               for k in KEYS)


def solve_on(device, problem, names):
    from jaxcal import ba
    from jaxcal.sim._solve import make_refine

    with jax.default_device(device):
        core = ba.make_core(problem, make_refine(names), ba.Gauge.controlled(), ba.SolveOptions(covariance=False))
        out = core(core.values(problem))
        platform = next(iter(out["points"].devices())).platform
        return {k: np.asarray(out[k]) for k in KEYS}, platform


def batched_on(device, problems, names):
    from jaxcal.ba.batched import solve_batch
    from jaxcal.sim.montecarlo import batch_values, make_core

    with jax.default_device(device):
        core = make_core(problems[0], names)
        vals, in_axes = batch_values(core, problems)
        return solve_batch(core, vals, in_axes)


def test_solve_on_the_gpu_equals_the_cpu():
    problems, names = _problem(1)
    gpu, where = solve_on(jax.devices("gpu")[0], problems[0], names)
    cpu, _ = solve_on(jax.devices("cpu")[0], problems[0], names)
    assert where == "gpu"
    assert _rel(gpu, cpu) < 1e-9


def test_batched_monte_carlo_on_the_gpu_equals_the_cpu():
    problems, names = _problem(4)
    gpu = batched_on(jax.devices("gpu")[0], problems, names)
    cpu = batched_on(jax.devices("cpu")[0], problems, names)
    assert gpu["shared"].all() and cpu["shared"].all()
    for k in range(len(problems)):
        assert _rel({q: gpu[q][k] for q in KEYS}, {q: cpu[q][k] for q in KEYS}) < 1e-9
