"""A residual term is one class: a user-defined camera-centre distance (a measured stereo
baseline) plugs into ba.solve(terms=...) without touching the solver, and the solve reaches
the minimum that scipy finds on the same dense residual function."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import jaxcal.ba as ba
from jaxcal.ba import normal
from jaxcal.ba.adjustment import problem_data
from jaxcal.ba.gauge import projection_centres
from jaxcal.ba.terms import AbstractTerm, TermBlocks, pose_cols
from jaxcal.geometry import so3
from tests.ba.synth import make_block
from tests.ba.test_solve import Dense


class CentreDistance(AbstractTerm):
    """(|C_a - C_b| - distance) / sigma for image pairs (a, b), C = -R^T t (m)."""

    a: jax.Array
    b: jax.Array
    distance: jax.Array
    sigma: jax.Array

    def _rows(self, rot, t, R0):
        def one(wa, ta, ra, wb, tb, rb, d, s):
            ca = -(so3.exp(wa) @ ra).T @ ta
            cb = -(so3.exp(wb) @ rb).T @ tb
            return ((jnp.linalg.norm(ca - cb) - d) / s)[None]
        return one, (rot[self.a], t[self.a], R0[self.a], rot[self.b], t[self.b], R0[self.b],
                     self.distance, self.sigma)

    def residual(self, st, frame):
        one, args = self._rows(frame.rot, frame.t, frame.R0)
        return jax.vmap(one)(*args)

    def linearize(self, st, frame):
        one, args = self._rows(frame.rot, frame.t, frame.R0)
        J = jax.vmap(jax.jacfwd(one, argnums=(0, 1, 3, 4)))(*args)
        cam_jac = jnp.concatenate(J, axis=2)  # (n, 1, 12): (w_a, t_a, w_b, t_b)
        cols = jnp.concatenate([pose_cols(st, self.a), pose_cols(st, self.b)], axis=1)
        return TermBlocks(residual=jax.vmap(one)(*args), cam_jac=cam_jac, cam_cols=cols)

    def num_conditions(self):
        return jnp.asarray(self.a.shape[0], jnp.float64)


@pytest.mark.slow  # CI time (20 s); user terms also run in test_term_autodiff and the tutorial
def test_user_term_plugs_in_and_reaches_the_scipy_minimum():
    # the block's shape and the plain solve's options are test_masks.py's: one compile serves both
    truth, start = make_block(seed=8, n_img=6, n_pt=50, noise_px=0.5, n_gcp=5)
    C = projection_centres(truth.quat_wxyz, truth.translation)
    d_true = np.linalg.norm(C[0] - C[3])
    term = CentreDistance(a=jnp.array([0]), b=jnp.array([3]),
                          distance=jnp.array([d_true + 0.05]), sigma=jnp.array([1e-3]))
    res = ba.solve(start, gauge=ba.Gauge.controlled(), terms=(term,),
                   options=ba.SolveOptions(covariance=True, ftol=1e-12))
    Cs = projection_centres(res.problem.quat_wxyz, res.problem.translation)
    got = np.linalg.norm(Cs[0] - Cs[3])
    plain = ba.solve(start, gauge=ba.Gauge.controlled(), options=ba.SolveOptions(covariance=False))
    Cp = projection_centres(plain.problem.quat_wxyz, plain.problem.translation)
    # the 1 mm baseline pulls the 5 cm-off distance most of the way (GCPs at 1 cm resist)
    assert abs(got - (d_true + 0.05)) < 0.5 * abs(np.linalg.norm(Cp[0] - Cp[3]) - (d_true + 0.05))
    # the same cost minimised by scipy on the dense residual (reprojection + GCP + baseline)
    dn = Dense(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    data = problem_data(dn.plan, start, terms=(term,))

    @jax.jit
    def r(x):
        from jax.flatten_util import ravel_pytree
        return ravel_pytree(normal.residual_fn(dn.st, dn.unravel(x), data))[0]

    J = jax.jit(jax.jacfwd(r))
    ref = scipy.optimize.least_squares(lambda x: np.asarray(r(x)), np.asarray(dn.x0),
                                       jac=lambda x: np.asarray(J(x)), method="lm",
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.isclose(res.summary.final_cost, ref.cost, rtol=1e-7), (res.summary.final_cost, ref.cost)
