"""The axis term's hand-written Jacobian blocks equal jax.jacfwd of its own residual rows
with respect to the solver's unknowns (pose increments omega about R0, translations,
intrinsics), at a generic state; the encoder prior's too."""

import types

import jax
import jax.numpy as jnp
import numpy as np

from jaxcal.ba.data import Frame
from jaxcal.geometry import so3
from jaxcal.turntable.term import AxisReprojectionTerm, EncoderPrior

N_IMG, N_PT = 5, 6
ST = types.SimpleNamespace(model="OPENCV", intr_cols=tuple(range(8)), n_img=N_IMG, k=8, n_cam=1)


def _frame(z, R0, X):
    rot = z[:3 * N_IMG].reshape(N_IMG, 3)
    t = z[3 * N_IMG:6 * N_IMG].reshape(N_IMG, 3)
    intr = z[6 * N_IMG:][None]
    return Frame(intrinsics=intr, R=so3.exp(rot) @ R0, t=t, X=X, R0=R0, rot=rot)


def _dense(blocks, n_cols):
    """(n * r, n_cols) Jacobian from a TermBlocks' (cam_jac, cam_cols)."""
    n, r, c = blocks.cam_jac.shape
    D = np.zeros((n, r, n_cols))
    for i in range(n):
        for j in range(c):
            D[i, :, int(blocks.cam_cols[i, j])] += np.asarray(blocks.cam_jac[i, :, j])
    return D.reshape(n * r, n_cols)


def _solver_order(J):
    """jacfwd over (rot (n_img 3), t (n_img 3), intr) -> the flat order (image: omega, t)."""
    rot, t, intr = J[:, :3 * N_IMG], J[:, 3 * N_IMG:6 * N_IMG], J[:, 6 * N_IMG:]
    per = [np.concatenate([rot[:, 3 * i:3 * i + 3], t[:, 3 * i:3 * i + 3]], 1) for i in range(N_IMG)]
    return np.concatenate(per + [intr], 1)


def test_axis_term_jacobian_matches_jacfwd():
    rng = np.random.default_rng(0)
    R0 = so3.exp(jnp.asarray(rng.normal(scale=0.3, size=(N_IMG, 3))))
    X = jnp.asarray(rng.uniform(0, 0.1, size=(N_PT, 3)))
    intr = np.array([3200.0, 3190.0, 640.0, 512.0, -0.1, 0.05, 1e-3, -1e-3])
    t = np.zeros((N_IMG, 3))
    t[0] = [0.0, 0.0, 0.7]  # board at position 0 in front of the camera
    t[1] = rng.normal(scale=0.05, size=3)
    z = jnp.asarray(np.concatenate([rng.normal(scale=0.1, size=3 * N_IMG), t.ravel(), intr]))
    term = AxisReprojectionTerm(pixels=jnp.asarray(rng.uniform(400, 800, (8, 2))),
                                weight=jnp.full(8, 2.0),
                                obs_img=jnp.asarray([2, 3, 4, 2, 3, 4, 2, 3], jnp.int32),
                                obs_pt=jnp.asarray(rng.integers(0, N_PT, 8), jnp.int32))
    blocks = jax.jit(lambda z: term.linearize(ST, _frame(z, R0, X)))(z)
    ref = jax.jit(jax.jacfwd(lambda z: term.residual(ST, _frame(z, R0, X)).ravel()))(z)
    got = _dense(blocks, 6 * N_IMG + 8)
    want = _solver_order(np.asarray(ref))
    # the theta blocks' translation columns are zero in the term (held DOFs, unused)
    for i in (2, 3, 4):
        want[:, 6 * i + 3:6 * i + 6] = 0.0
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    np.testing.assert_allclose(blocks.residual, jax.jit(lambda z: term.residual(ST, _frame(z, R0, X)))(z),
                               rtol=1e-12)
    assert np.abs(want).max() > 1.0  # the comparison is not vacuous


def test_encoder_prior_jacobian_and_wrapping():
    R0 = so3.exp(jnp.asarray([[0, 0, 0.0], [0, 0, 0], [0, 0, 3.0], [0, 0, -3.0], [0, 0, 1.0]]))
    X = jnp.zeros((N_PT, 3))
    term = EncoderPrior(image=jnp.asarray([2, 3, 4], jnp.int32),
                        angle=jnp.asarray([-3.1, 3.1, 1.0]), weight=jnp.asarray([10.0, 10.0, 0.0]))
    z = jnp.concatenate([jnp.zeros(6 * N_IMG), jnp.ones(8)])
    e = np.asarray(jax.jit(lambda z: term.residual(ST, _frame(z, R0, X)))(z)).ravel()
    # 3.0 vs -3.1 rad: 2 pi - 6.1 apart, not 6.1; weight 0: no row value
    np.testing.assert_allclose(e, [10 * (3.0 + 3.1 - 2 * np.pi), 10 * (-3.0 - 3.1 + 2 * np.pi), 0.0],
                               atol=1e-12)
    blocks = jax.jit(lambda z: term.linearize(ST, _frame(z, R0, X)))(z)
    ref = jax.jit(jax.jacfwd(lambda z: term.residual(ST, _frame(z, R0, X)).ravel()))(z)
    np.testing.assert_allclose(_dense(blocks, 6 * N_IMG + 8), _solver_order(np.asarray(ref)),
                               atol=1e-12)
    assert float(term.num_conditions()) == 2.0
