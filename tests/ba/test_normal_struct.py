"""`normal_blocks_struct` (the LM state's initial blocks, built without tracing the
reprojection Jacobian) has exactly the shapes and dtypes of `normal_blocks` itself, as
jax.eval_shape traces them: plain, with every prior term (GCPs, camera positions,
intrinsics), and on the chunked path of >= CHUNKED_MIN_OBS observations. Tracing only."""

import equinox as eqx
import jax
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba.adjustment import problem_data
from jaxcal.ba.data import initial_unknowns
from jaxcal.ba.gauge import projection_centres
from jaxcal.ba.normal import CHUNKED_MIN_OBS, normal_blocks, normal_blocks_struct
from jaxcal.ba.plan import analyze
from tests.ba.synth import make_block


def _with_priors():
    truth, start = make_block(seed=2, n_img=6, n_pt=60, n_gcp=4, model="OPENCV")
    C = projection_centres(truth.quat_wxyz, truth.translation)
    P = truth.intrinsics.shape
    return start.replace(position_prior_xyz=C, position_prior_sigma=np.full(C.shape, 0.05),
                         intrinsic_prior_mean=truth.intrinsics.copy(),
                         intrinsic_prior_cov=np.diag(np.full(P[1], 4.0))[None])


def _chunked():
    n_img = 40
    n_pt = CHUNKED_MIN_OBS // n_img + 10
    return make_block(seed=3, n_img=n_img, n_pt=n_pt)[1]


@pytest.mark.parametrize("case", ["plain", "priors", "chunked"])
def test_struct_equals_the_traced_shapes(case):
    problem = {"plain": lambda: make_block(seed=1)[1], "priors": _with_priors,
               "chunked": _chunked}[case]()
    plan = analyze(problem, ba.Refine(intrinsics="all"), ba.Gauge.controlled()
                   if case == "priors" else ba.Gauge.free(), ba.SolveOptions())
    st = plan.structure
    data = problem_data(plan, problem)
    y = initial_unknowns(st, data)
    if case == "chunked":
        assert st.n_obs >= CHUNKED_MIN_OBS
    if case == "priors":
        assert len(data.priors) == 3
    want = eqx.filter_eval_shape(normal_blocks, st, y, data, data.pose_mask)
    got = normal_blocks_struct(st, y, data, data.pose_mask)
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        assert (a.shape, a.dtype) == (b.shape, b.dtype)
