"""Pose blocks that no image observation sees (the unknowns of rig, hand-eye and axis terms)
enter a solve through a term's `support`, and single pose DOFs can be held
(Refine(fixed_pose_dofs=...)): a block tied to an image by a tight pose-equality term comes
out at that image's adjusted pose, and a held DOF comes back bitwise unchanged."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.ba.terms import AbstractTerm, TermBlocks, pose_cols
from jaxcal.geometry import so3
from tests.ba.synth import make_block


class PoseEquals(AbstractTerm):
    """(log(R_b R_a^T), t_b - t_a) / sigma: pose block b equals image a's pose (6 rows)."""

    a: jax.Array
    b: jax.Array
    sigma: float = eqx.field(static=True, default=1e-6)
    declare: bool = eqx.field(static=True, default=True)

    def _one(self, wa, ta, ra, wb, tb, rb):
        Ra, Rb = so3.exp(wa) @ ra, so3.exp(wb) @ rb
        return jnp.concatenate([so3.log(Rb @ Ra.T), tb - ta]) / self.sigma

    def _args(self, fr):
        return (fr.rot[self.a], fr.t[self.a], fr.R0[self.a], fr.rot[self.b], fr.t[self.b],
                fr.R0[self.b])

    def residual(self, st, frame):
        return jax.vmap(self._one)(*self._args(frame))

    def linearize(self, st, frame):
        args = self._args(frame)
        J = jax.vmap(jax.jacfwd(self._one, argnums=(0, 1, 3, 4)))(*args)
        cols = jnp.concatenate([pose_cols(st, self.a), pose_cols(st, self.b)], axis=1)
        return TermBlocks(residual=jax.vmap(self._one)(*args),
                          cam_jac=jnp.concatenate(J, axis=2), cam_cols=cols)

    def num_conditions(self):
        return jnp.asarray(6.0 * self.a.shape[0])

    def support(self, n_img, n_cam):
        img = np.zeros(n_img, bool)
        if self.declare:
            img[np.asarray(self.b)] = True
        return img, np.zeros(n_cam, bool)


def _with_block(start):
    """`start` plus one pose block (image n_img, no observations) near image 0's pose."""
    q = np.concatenate([start.quat_wxyz, start.quat_wxyz[:1] + 0.01])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = np.concatenate([start.translation, start.translation[:1] + 0.1])
    return start.replace(quat_wxyz=q, translation=t,
                         image_camera=np.concatenate([start.image_camera, [0]]))


@pytest.mark.slow  # 14 s on 2 cores: CI time
def test_a_pose_block_seen_only_by_a_term():
    _, start = make_block(seed=3, n_img=6, n_pt=40, noise_px=0.3, n_gcp=5)
    prob = _with_block(start)
    j = prob.num_images - 1
    opts = ba.SolveOptions(ftol=1e-14, xtol=1e-14, covariance=False)
    with pytest.raises(ValueError, match=f"image {j} has no observations"):
        ba.solve(prob, gauge=ba.Gauge.controlled(), options=opts,
                 terms=(PoseEquals(jnp.array([0]), jnp.array([j]), declare=False),))
    res = ba.solve(prob, gauge=ba.Gauge.controlled(), options=opts,
                   terms=(PoseEquals(jnp.array([0]), jnp.array([j])),))
    plain = ba.solve(start, gauge=ba.Gauge.controlled(), options=opts)
    out = res.problem
    # the block sits on image 0's pose; and the term changed nothing else (1e-6 sigma, zero
    # residual at the optimum): image 0 is where the plain solve puts it
    R0 = so3.matrix_from_quat(jnp.asarray(out.quat_wxyz[0]))
    Rj = so3.matrix_from_quat(jnp.asarray(out.quat_wxyz[j]))
    assert float(jnp.linalg.norm(so3.log(Rj @ R0.T))) < 1e-9
    np.testing.assert_allclose(out.translation[j], out.translation[0], atol=1e-9)
    np.testing.assert_allclose(out.translation[0], plain.problem.translation[0], atol=1e-7)


def test_held_pose_dofs_come_back_unchanged():
    _, start = make_block(seed=4, n_img=6, n_pt=40, noise_px=0.3, n_gcp=5)
    opts = ba.SolveOptions(ftol=1e-12, covariance=False)
    res = ba.solve(start, refine=ba.Refine(fixed_pose_dofs=((2, 5), (3, 3))), gauge=ba.Gauge.controlled(),
                   options=opts)
    t = res.problem.translation
    assert t[2, 2] == start.translation[2, 2] and t[3, 0] == start.translation[3, 0]
    assert abs(t[2, 0] - start.translation[2, 0]) > 1e-6  # the other DOFs moved
    with pytest.raises(ValueError, match="fixed_pose_dofs"):
        ba.solve(start, refine=ba.Refine(fixed_pose_dofs=((2, 6),)), gauge=ba.Gauge.controlled())
