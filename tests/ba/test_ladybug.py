"""The real BAL Ladybug-49 problem reaches Ceres's final cost (recorded once by
tests/reference/make_ladybug_ceres.py; Ceres is not run here)."""

import json
from pathlib import Path

import numpy as np
import pytest

import jaxcal.ba as ba

HERE = Path(__file__).resolve().parent
DATA = HERE.parent / "data" / "bal" / "problem-49-7776-pre.txt.bz2"
REF = HERE.parent / "reference" / "ladybug_ceres.json"


@pytest.mark.parametrize("linear_solver", ["cholesky", pytest.param("pcg", marks=pytest.mark.slow)])
def test_ladybug_reaches_the_ceres_final_cost(linear_solver):
    from jaxcal.io.bal import read_bal

    ref = json.loads(REF.read_text())
    problem = read_bal(DATA, points_behind="drop")
    assert problem.num_observations == ref["num_observations"]
    res = ba.solve(problem, refine=ba.Refine(), gauge=ba.Gauge.free(),
                   options=ba.SolveOptions(linear_solver=linear_solver, covariance=False),
                   throw=True)
    s = res.summary
    assert np.isclose(s.initial_cost, ref["initial_cost"], rtol=1e-10)
    assert s.final_cost <= ref["final_cost"] * (1 + 1e-6), (s.final_cost, ref["final_cost"])
    assert s.iterations <= 2 * ref["iterations"]
