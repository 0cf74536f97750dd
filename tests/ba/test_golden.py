"""The BA core reproduces the golden results recorded before its v2 refactor
(tests/reference/ba_golden.json, made by tests/reference/make_ba_golden.py through the public
`ba.solve`): final cost, every parameter and the posterior sigmas agree to 1e-9 relative.

The PCG cases are the exception: an inexact (eta = 0.1) linear solve makes the LM path depend
on floating-point rounding, which differs between CPUs (XLA generates code per instruction
set), and the ftol test then stops a step earlier or later: recorded on one machine, gcp_lm_pcg
ended 1.7e-4 above the golden cost on an AMD EPYC. There the termination must agree and the
final cost must lie within PCG_RTOL of the golden one and never below the exact (Cholesky)
minimum by more than rounding."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import jaxcal.ba as ba
from tests.reference.make_ba_golden import cases, record

GOLDEN = json.loads((Path(__file__).parents[1] / "reference" / "ba_golden.json").read_text())
CASES = cases()
RTOL = 1e-9
PCG_RTOL = 1e-3


def _close(got, want, what):
    got, want = np.asarray(got, float), np.asarray(want, float)
    scale = max(float(np.max(np.abs(want))), 1e-300)
    err = float(np.max(np.abs(got - want))) / scale
    assert err <= RTOL, f"{what}: max relative difference {err:.2e} > {RTOL:.0e}"


# CI time: cases whose features other CI tests cover (BAL free gauge: test_ladybug; first
# pose gauge: test_gauge; fixed subsets: test_masks; Huber + PCG: test_robust, gcp_lm_pcg;
# Gauss-Newton: test_solve's GN-vs-LM; inner gauge: test_gauge's inner-vs-first-pose; a held
# group: test_solve's bitwise-unchanged test) run with -m slow
SLOW_CASES = ("bal_free", "first_pose", "fixed_subset", "huber_pcg", "gcp_gn", "inner",
              "two_groups_one_fixed")


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES else n
                                  for n in sorted(GOLDEN["cases"])])
def test_core_reproduces_the_pre_refactor_golden_result(name):
    problem, refine, gauge, options = CASES[name]
    res = ba.solve(problem, refine=refine, gauge=gauge, options=options, throw=False)
    got, want = record(res), GOLDEN["cases"][name]
    assert got["termination"] == want["termination"]
    assert got["num_outliers_rejected"] == want["num_outliers_rejected"]
    if options.linear_solver == "pcg":
        rel = abs(got["final_cost"] - want["final_cost"]) / want["final_cost"]
        assert rel <= PCG_RTOL, f"{name}.final_cost: {got['final_cost']} vs {want['final_cost']}"
        exact = name.replace("_pcg", "_cholesky")
        if exact in GOLDEN["cases"]:
            assert got["final_cost"] >= GOLDEN["cases"][exact]["final_cost"] * (1 - 1e-9)
        return
    for key in ("final_cost", "initial_cost", "intrinsics", "translation", "points"):
        _close(got[key], want[key], f"{name}.{key}")
    # quaternions up to sign
    q, q0 = np.asarray(got["quat_wxyz"]), np.asarray(want["quat_wxyz"])
    q = q * np.sign(np.sum(q * q0, axis=1, keepdims=True))
    _close(q, q0, f"{name}.quat_wxyz")
    if want.get("sigma0") is not None:
        _close(got["sigma0"], want["sigma0"], f"{name}.sigma0")
    if "intrinsics_sigma" in want:
        _close(np.concatenate(got["intrinsics_sigma"]), np.concatenate(want["intrinsics_sigma"]),
               f"{name}.intrinsics_sigma")
