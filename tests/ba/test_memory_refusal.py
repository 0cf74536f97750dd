"""A problem whose dense matrices would not fit the memory available is refused before
anything compiles, with the estimate and the path that fits (the estimate's closed form:
3 n_c^2 float64 values)."""

from __future__ import annotations

import pytest

import jaxcal.ba as ba
from jaxcal.runtime import memory
from tests.ba.synth import make_block


def test_dense_solver_refused_beyond_available_memory(monkeypatch):
    _, start = make_block(seed=1, n_img=5, n_pt=30, noise_px=0.3, n_gcp=4)
    plan = ba.analyze(start, ba.Refine(), ba.Gauge.controlled(),
                      ba.SolveOptions(linear_solver="cholesky", covariance=False))
    n_c = plan.structure.n_c
    need = 3 * 8 * n_c ** 2
    monkeypatch.setattr(memory, "available_bytes", lambda: need - 1)
    with pytest.raises(ValueError, match=rf"needs about .* for {n_c} camera-side unknowns.*"
                                         "sparse_cholesky"):
        ba.solve(start, plan=plan)
    with pytest.raises(ValueError, match="dense posterior covariance.*covariance=False"):
        ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.controlled(),
                 options=ba.SolveOptions(linear_solver="sparse_cholesky", covariance=True))
