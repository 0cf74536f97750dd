"""The host-stepped solve (ba.execution.stepped: one executable per phase of a step, for the compiler's
peak memory) takes the same steps as the one-executable optimistix loop (lm.run_solve, what
`Core` jits and vmaps and a sharded solve runs): same iterates, costs, step counts and
termination, on a solve with rejected trial steps."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba.adjustment import _core_options, problem_data
from jaxcal.ba.execution.fused import JITTED as _JITTED
from jaxcal.runtime.executables import compiled
from jaxcal.ba.lm import Termination
from jaxcal.ba.plan import analyze
from jaxcal.ba.execution.stepped import factors_apart, run_stepped
from tests.ba.synth import make_block


def _both(options):
    _, start = make_block(seed=3, n_img=6, n_pt=60)
    plan = analyze(start, ba.Refine(intrinsics="all"), ba.Gauge.first_pose_and_scale(), options)
    st, opts = plan.structure, _core_options(options)
    data = problem_data(plan, start)
    stepped, _, _ = run_stepped(st, opts, data)
    # compiled as `solve` compiles it (jaxcal.runtime.compile.compile_lowered: the same XLA options)
    loop_exe, _ = compiled("solve", _JITTED["solve"], st, opts, data)
    loop = jax.block_until_ready(loop_exe(data))
    apart = factors_apart(st, opts, data)
    return (jax.tree_util.tree_map(np.asarray, stepped), jax.tree_util.tree_map(np.asarray, loop),
            apart)


def _same(a, b):
    for key in ("num_steps", "num_accepted", "termination", "successful", "max_steps_reached",
                "nonfinite"):
        assert int(a[key]) == int(b[key]), (key, a[key], b[key])
    for key in ("initial_cost", "final_cost", "intrinsics", "quat_wxyz", "translation", "points"):
        err = np.max(np.abs(a[key] - b[key])) / max(1e-300, float(np.max(np.abs(b[key]))))
        assert err <= 1e-12, f"{key}: relative difference {err:.1e}"


def test_stepped_solve_takes_the_loops_steps():
    # a large initial radius (small damping) makes the first trial steps overshoot: rejected
    a, b, apart = _both(ba.SolveOptions(covariance=False, initial_radius=1e16))
    assert apart  # dense Cholesky: S is factored by a phase of its own
    _same(a, b)
    assert int(a["termination"]) != Termination.RUNNING and bool(a["successful"])
    assert int(a["num_accepted"]) < int(a["num_steps"])  # the rejected-step path ran


@pytest.mark.slow
def test_stepped_solve_stops_at_max_steps_as_the_loop():
    a, b, _ = _both(ba.SolveOptions(covariance=False, max_steps=2))
    _same(a, b)
    assert bool(a["max_steps_reached"]) and int(a["num_steps"]) == 3


def test_stepped_pcg_solve_takes_the_loops_steps():
    # PCG's state holds the whole operator: it factors (preconditions) inside `descend`
    a, b, apart = _both(ba.SolveOptions(covariance=False, linear_solver="pcg"))
    assert not apart
    _same(a, b)
    assert bool(a["successful"])
