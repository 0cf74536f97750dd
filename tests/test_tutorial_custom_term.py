"""docs/tutorials/custom-term.md runs as written: its term (blocks and a row, no Jacobian)
plugs into ba.solve, and the solve equals the one with a hand-coded Jacobian of the same
rows; its scale bar (two points in one row, kept on the camera side) equals the same rows
with a hand-written Jacobian too."""

from __future__ import annotations

import contextlib
import io
import re
import sys
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal import ba
from jaxcal.ba import residuals as res
from jaxcal.ba.terms import AbstractTerm, TermBlocks, pose_cols
from jaxcal.geometry import so3

PAGE = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "custom-term.md"


@pytest.fixture(scope="module")
def page():
    """Execute the page's python code blocks in order, as one module (dataclasses, so
    equinox, look their class's module up; this file's __future__ flags stay out); once for
    the module's tests. Returns (namespace, printed output)."""
    module = types.ModuleType("custom_term_tutorial")
    sys.modules[module.__name__] = module
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)
    assert len(blocks) >= 3
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            for code in blocks:
                exec(compile(code, str(PAGE), "exec", dont_inherit=True), module.__dict__)
    finally:
        del sys.modules[module.__name__]
    return module.__dict__, out.getvalue()


def _hand_coded(term_cls):
    """The tutorial's term with its residual and Jacobian written out: C = -R^T t, and with
    R = exp(omega) R0, dC/d omega = -R^T [t]x J_l(omega), dC/dt = -R^T."""

    class HandCodedDistance(term_cls):
        def blocks(self):
            return None  # this reference owes nothing to the derived path

        def _gap(self, frame):
            C = -jnp.einsum("nji,nj->ni", frame.R, frame.t)
            d = C[self.a] - C[self.b]
            return d, jnp.sqrt(jnp.sum(d * d, axis=1))

        def residual(self, st, frame):
            _, n = self._gap(frame)
            return ((n - self.distance) / self.sigma)[:, None]

        def linearize(self, st, frame):
            d, n = self._gap(frame)
            u = d / n[:, None] / self.sigma[:, None]
            Jl = jax.vmap(res.left_jacobian)(frame.rot)

            def dC(i):
                Rt = jnp.swapaxes(frame.R[i], 1, 2)
                return -Rt @ so3.hat(frame.t[i]) @ Jl[i], -Rt

            (wa, ta), (wb, tb) = dC(self.a), dC(self.b)
            uJ = lambda J: jnp.einsum("ni,nij->nj", u, J)  # noqa: E731
            cam = jnp.concatenate([uJ(wa), uJ(ta), -uJ(wb), -uJ(tb)], axis=1)[:, None, :]
            cols = jnp.concatenate([pose_cols(st, self.a.astype(jnp.int32)),
                                    pose_cols(st, self.b.astype(jnp.int32))], axis=1)
            return TermBlocks(residual=self.residual(st, frame), cam_jac=cam, cam_cols=cols)

    return HandCodedDistance


def test_the_tutorial_term_solves_as_its_hand_coded_jacobian(page):
    ns, out = page
    assert "adjusted targets" in out
    assert "adjusted distance" in out
    term_cls, tape, result = ns["StationDistance"], ns["tape"], ns["result"]
    assert result.summary.success
    # the derived Jacobian is the hand-coded one where the solve starts
    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import frame, initial_unknowns

    ref_cls = _hand_coded(term_cls)
    ref = ref_cls(a=tape.a, b=tape.b, distance=tape.distance, sigma=tape.sigma)
    plan = ba.analyze(ns["problem"], ns["refine"], ba.Gauge.controlled(), ns["options"],
                      extra_terms=(tape,))
    st = plan.structure
    data = problem_data(plan, ns["problem"], terms=(tape,))
    fr = frame(st, initial_unknowns(st, data), data)
    auto, hand = AbstractTerm.linearize(tape, st, fr), ref.linearize(st, fr)
    np.testing.assert_allclose(auto.cam_jac, hand.cam_jac, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(auto.cam_cols, hand.cam_cols)
    # and the solve with it lands on the same adjustment
    got = ba.solve(ns["problem"], refine=ns["refine"], gauge=ba.Gauge.controlled(),
                   terms=(ref,), options=ns["options"])
    assert got.summary.iterations == result.summary.iterations
    for name in ("quat_wxyz", "translation", "points", "intrinsics"):
        np.testing.assert_allclose(getattr(got.problem, name), getattr(result.problem, name),
                                   rtol=0, atol=1e-10, err_msg=name)


def test_the_tutorial_scale_bar_solves_as_its_hand_coded_jacobian(page):
    from tests.ba.test_kept_points import HandScaleBar

    ns, _ = page
    bar, barred = ns["bar"], ns["barred"]
    assert barred.summary.success
    assert barred.plan.structure.kept_points == (0, 1)
    hand = HandScaleBar(a=bar.a, b=bar.b, length=bar.length, sigma=bar.sigma)
    got = ba.solve(ns["problem"], refine=ns["refine"], gauge=ba.Gauge.controlled(),
                   terms=(hand,), options=ns["options"])
    for name in ("quat_wxyz", "translation", "points"):
        np.testing.assert_allclose(getattr(got.problem, name), getattr(barred.problem, name),
                                   rtol=0, atol=1e-10, err_msg=name)
    # the bar, much tighter than the rays, sets the targets' distance
    X = barred.problem.points
    assert abs(np.linalg.norm(X[0] - X[1]) - float(bar.length[0])) < 1e-3
