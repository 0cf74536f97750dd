"""`ba.batched.solve_batch` (Monte Carlo trials on one shared linearisation) against independent
solves: a Gauss-Newton step on each trial's own normal equations does not move its result
(< 1e-11 in |d| / (1 + |y|) over every unknown), its cost is not above the LM loop's, it equals
a tightly converged Levenberg-Marquardt of that trial alone to 1e-9 (slow), and a shared iteration that cannot converge
hands the trial to the ordinary core (whose result it then returns, bit for bit)."""

import jax
import numpy as np
import pytest

from jaxcal import ba
from jaxcal.ba.batched import gauss_newton_distance, solve_batch, take_trial
from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, simulate_block
from jaxcal.sim._solve import make_refine
from jaxcal.sim.dome import scenario_inputs
from jaxcal.sim.montecarlo import batch_values, make_core, trial_problems

KEYS = ("intrinsics", "quat_wxyz", "translation", "points")
TRIALS = 4


@pytest.fixture(scope="module")
def setup():
    design = BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=300, check_per_side=4)
    sc = Scenario("mc", design=design, noise=NoiseSpec(position_sigma_m=0.025), calibration="self")
    block = simulate_block(design)
    intr0, prior, names = scenario_inputs(sc, block, None)
    problems = trial_problems(block, sc, intr0, prior, TRIALS)
    core = make_core(problems[0], names)
    vals, in_axes = batch_values(core, problems)
    return problems, names, core, vals, in_axes


def _rel(a, b):
    return max(float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])) / (1.0 + np.abs(np.asarray(b[k])))))
               for k in KEYS)


@pytest.fixture(scope="module")
def batched(setup):
    problems, names, core, vals, in_axes = setup
    return solve_batch(core, vals, in_axes)


def test_each_trial_ends_at_its_own_minimum(setup, batched):
    problems, names, core, vals, in_axes = setup
    out = batched
    assert out["shared"].all() and out["num_fallback"] == 0
    assert (out["termination"] == int(ba.Termination.XTOL)).all() and out["successful"].all()
    for k in range(TRIALS):
        mine = {key: out[key][k] for key in KEYS}
        # a Gauss-Newton step on the trial's own normal equations does not move it
        assert gauss_newton_distance(core, take_trial(vals, in_axes, k), mine) < 1e-11
        # and its cost is not above the one the LM loop stops at (default tolerances)
        loop = core(take_trial(vals, in_axes, k))
        assert out["final_cost"][k] <= float(loop["final_cost"]) * (1 + 1e-12)
    # the trials really differ (the checks are not vacuous)
    assert _rel({key: out[key][1] for key in KEYS}, {key: out[key][0] for key in KEYS}) > 1e-6


@pytest.mark.slow
def test_each_trial_equals_its_own_tightly_converged_solve(setup, batched):
    problems, names, core, vals, in_axes = setup
    out = batched
    tight = ba.make_core(problems[0], make_refine(names), ba.Gauge.controlled(),
                         ba.SolveOptions(covariance=False, ftol=1e-15, xtol=1e-15, gtol=1e-14, max_steps=200))
    loose = []
    for k, p in enumerate(problems):
        ref = jax.tree_util.tree_map(np.asarray, tight(tight.values(p)))
        mine = {key: out[key][k] for key in KEYS}
        assert _rel(mine, ref) < 1e-9, k
        assert abs(out["final_cost"][k] - ref["final_cost"]) <= 1e-12 * ref["final_cost"]
        loose.append(_rel(jax.tree_util.tree_map(np.asarray, core(take_trial(vals, in_axes, k))), ref))
    assert max(loose) > 1e-9  # the default-tolerance loop is further from the minimum


def test_a_trial_that_does_not_converge_is_solved_by_the_core(setup):
    problems, names, core, vals, in_axes = setup
    out = solve_batch(core, vals, in_axes, max_iterations=1)  # one chord step: never converged
    assert not out["shared"].any() and out["num_fallback"] == TRIALS
    for k in range(TRIALS):
        ref = jax.tree_util.tree_map(np.asarray, core(take_trial(vals, in_axes, k)))
        for key in KEYS:
            np.testing.assert_array_equal(out[key][k], ref[key])
        assert out["termination"][k] == ref["termination"]
    bare = solve_batch(core, vals, in_axes, max_iterations=1, fallback=False)
    assert not bare["successful"].any() and bare["max_steps_reached"].all()


def test_trials_with_different_fix_patterns_are_refused(setup):
    import equinox as eqx
    import jax.numpy as jnp

    problems, names, core, vals, in_axes = setup
    masks = jnp.stack([vals.pose_mask] * TRIALS).at[1, 0].set(0.0)
    v2 = eqx.tree_at(lambda d: d.pose_mask, vals, masks)
    a2 = eqx.tree_at(lambda d: d.pose_mask, in_axes, 0, is_leaf=lambda x: x is None)
    with pytest.raises(ValueError, match="pose_mask differs between trials"):
        solve_batch(core, v2, a2)
