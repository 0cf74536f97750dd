"""Point-point coupling: a scale bar between two targets keeps both points on the camera
side (`Structure.kept_points`), where its coupling is assembled. Checked against references
that do not share the assembly: the autodiff term equals the same rows with a hand-written
Jacobian, the solution is a stationary point of the total cost written out in plain jax (its
gradient by jax.grad), and the bar moves the two targets to its length."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba.terms import AbstractTerm, Blocks, TermBlocks, kept_point_cols
from jaxcal.camera import get_model
from jaxcal.geometry import so3
from tests.ba.synth import make_block


class ScaleBar(AbstractTerm):
    """(|X_a - X_b| - length) / sigma (m)."""

    a: jax.Array
    b: jax.Array
    length: jax.Array
    sigma: jax.Array

    def blocks(self):
        return Blocks(points=(self.a, self.b))

    def row(self, k, v):
        return (jnp.linalg.norm(v.points[0] - v.points[1]) - self.length[k]) / self.sigma[k]

    def num_conditions(self):
        return jnp.asarray(float(self.a.shape[0]))


class HandScaleBar(ScaleBar):
    """The same rows with the Jacobian written out: d|d|/dX_a = d / |d| = -d|d|/dX_b."""

    def residual(self, st, frame):
        d = frame.X[self.a] - frame.X[self.b]
        return ((jnp.linalg.norm(d, axis=1) - self.length) / self.sigma)[:, None]

    def linearize(self, st, frame):
        d = frame.X[self.a] - frame.X[self.b]
        u = d / jnp.linalg.norm(d, axis=1, keepdims=True) / self.sigma[:, None]
        J = jnp.concatenate([u, -u], axis=1)[:, None, :]
        cols = jnp.concatenate([kept_point_cols(st, self.a), kept_point_cols(st, self.b)], 1)
        return TermBlocks(residual=self.residual(st, frame), cam_jac=J, cam_cols=cols)


@pytest.fixture(scope="module")
def block():
    truth, start = make_block(seed=5, n_img=6, n_pt=40, noise_px=0.5, n_gcp=4)
    true_len = float(np.linalg.norm(truth.points[7] - truth.points[9]))
    return truth, start, true_len


def _bar(cls, length, sigma=1e-4):
    return cls(a=jnp.array([7]), b=jnp.array([9]), length=jnp.array([length]),
               sigma=jnp.array([sigma]))


OPTS = ba.SolveOptions(ftol=1e-15, xtol=1e-15, gtol=1e-15, max_steps=60, covariance=True)


def _total_cost(problem, bar, x):
    """0.5 |r|^2 over the reprojection, GCP and bar rows, in plain jax, as a function of the
    points x (n_pt, 3) with everything else at the problem's values."""
    model = get_model(problem.model)
    R = so3.matrix_from_quat(jnp.asarray(problem.quat_wxyz))
    t = jnp.asarray(problem.translation)
    oi, op = problem.obs_image, problem.obs_point
    pc = jnp.einsum("nij,nj->ni", R[oi], x[op]) + t[oi]
    uv, _ = jax.vmap(model.project, in_axes=(None, 0))(jnp.asarray(problem.intrinsics[0]), pc)
    r = (uv - problem.obs_pixels) / np.asarray(problem.obs_sigma_px)[:, None]
    g = (x[problem.gcp_point] - problem.gcp_xyz) / problem.gcp_sigma
    d = jnp.linalg.norm(x[bar.a] - x[bar.b], axis=1)
    e = (d - bar.length) / bar.sigma
    return 0.5 * (jnp.sum(r * r) + jnp.sum(g * g) + jnp.sum(e * e))


@pytest.mark.slow  # three compiled solves; in CI the tutorial's scale bar test covers the path
def test_scale_bar_solve(block):
    truth, start, true_len = block
    length = true_len + 0.01  # a bar 1 cm longer than the two targets' true distance
    refine = ba.Refine(intrinsics=())
    plan = ba.analyze(start, refine, ba.Gauge.controlled(), OPTS, extra_terms=(_bar(ScaleBar, length),))
    assert plan.structure.kept_points == (7, 9)
    assert plan.layout.label(plan.structure.kept_col0 + 4) == "point9.Y"
    res = ba.solve(start, refine=refine, gauge=ba.Gauge.controlled(), options=OPTS,
                   terms=(_bar(ScaleBar, length),))
    hand = ba.solve(start, refine=refine, gauge=ba.Gauge.controlled(), options=OPTS,
                    terms=(_bar(HandScaleBar, length),))
    assert res.summary.success and hand.summary.success
    X, Xh = res.problem.points, hand.problem.points
    assert np.max(np.abs(X - Xh)) < 1e-10
    np.testing.assert_allclose(res.problem.translation, hand.problem.translation, atol=1e-10)
    # the 0.1 mm bar holds the targets at its length
    assert abs(np.linalg.norm(X[7] - X[9]) - length) < 1e-4
    # a stationary point of the cost written out independently (points' gradient)
    g = jax.grad(lambda x: _total_cost(res.problem, _bar(ScaleBar, length), x))(jnp.asarray(X))
    plain = ba.solve(start, refine=refine, gauge=ba.Gauge.controlled(), options=OPTS)
    g0 = jax.grad(lambda x: _total_cost(plain.problem, _bar(ScaleBar, length), x))(
        jnp.asarray(plain.problem.points))
    assert float(jnp.max(jnp.abs(g))) < 1e-6 * float(jnp.max(jnp.abs(g0)))
    # the kept points' sigmas come from the camera-side covariance: the bar tightens their
    # separation, so they stay finite and positive
    cc = res.camera_covariance()
    k = [cc["labels"].index(f"point7.{c}") for c in "XYZ"]
    assert np.all(np.isfinite(np.diag(cc["cov"])[k])) and np.all(np.diag(cc["cov"])[k] > 0)


def test_kept_points_refusals(block):
    _, start, true_len = block
    bar = _bar(ScaleBar, true_len)
    with pytest.raises(ValueError, match="does not take yet"):
        ba.analyze(start, ba.Refine(), ba.Gauge.controlled(),
                   ba.SolveOptions(linear_solver="pcg"), extra_terms=(bar,))
    lonely = ScaleBar(a=jnp.array([7]), b=jnp.array([40]), length=jnp.array([1.0]),
                      sigma=jnp.array([1.0]))
    with pytest.raises(ValueError, match="point 40"):
        ba.analyze(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions(),
                   extra_terms=(lonely,))


def test_kept_blocks_struct_equals_the_traced_shapes(block):
    """The LM state's initial blocks (`normal_blocks_struct`) include the kept points' blocks
    exactly as `normal_blocks` builds them (tracing only, no compile)."""
    import equinox as eqx

    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import initial_unknowns
    from jaxcal.ba.normal import normal_blocks, normal_blocks_struct

    _, start, true_len = block
    bar = _bar(ScaleBar, true_len)
    plan = ba.analyze(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions(),
                      extra_terms=(bar,))
    st = plan.structure
    data = problem_data(plan, start, terms=(bar,))
    y = initial_unknowns(st, data)
    want = eqx.filter_eval_shape(normal_blocks, st, y, data, data.pose_mask)
    got = normal_blocks_struct(st, y, data, data.pose_mask)
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        assert (a.shape, a.dtype) == (b.shape, b.dtype)
    assert want.gc.shape == (st.n_c,) and st.n_c == st.kept_col0 + 6
