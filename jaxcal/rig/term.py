"""Residual terms of a camera rig in the bundle adjuster (`jaxcal.ba.solve(terms=...)`).

Unknowns are pose blocks ("images" of the BundleProblem that no image observation sees):
* `sensor_from_rig` of every camera c (block `sensor[c]`): p_sensor = R_c p_rig + t_c; the
  reference camera's block is held at the identity (Refine(fixed_images=...));
* `rig_from_board` of every frame f (block `frame[f]`): p_rig = R_f p_board + t_f.
Board corners are known (fixed) points; a corner X seen by camera c in frame f projects as
img_from_cam(theta_c, cam_from_board X) with cam_from_board = sensor_from_rig_c @ rig_from_board_f
(R = R_c R_f, t = R_c t_f + t_c), through intrinsic group c.

Rotations are solved as left increments R = exp(omega) R0 (the solver's convention, see
`jaxcal.ba.terms`); Jacobians are jax.jacfwd of the composed residual of one observation.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..ba import residuals as res
from ..ba.terms import AbstractTerm, TermBlocks, intrinsic_cols, pose_cols
from ..camera import get_model
from ..geometry import so3


def compose(R_a, t_a, R_b, t_b):
    """a @ b of rigid transforms: (R_a R_b, R_a t_b + t_a)."""
    return R_a @ R_b, R_a @ t_b + t_a


class RigReprojection(AbstractTerm):
    """Reprojection rows of rig observations: board point `points[k]` (m, board frame) seen
    by camera `sensor[k]` (pose block and intrinsic group index) in frame block `frame[k]` at
    `pixels[k]` (px, the model's pixel convention), weight 1 / sigma_px (0: excluded)."""

    pixels: Float[Array, "n 2"]
    points: Float[Array, "n 3"]
    weight: Float[Array, " n"]
    sensor: Int[Array, " n"]  # pose block of the camera's sensor_from_rig (= its group)
    group: Int[Array, " n"]  # intrinsic group of the camera
    frame: Int[Array, " n"]  # pose block of the frame's rig_from_board

    def _one(self, model, w_s, t_s, r_s, w_f, t_f, r_f, theta, X, pixel, weight):
        R, t = compose(so3.exp(w_s) @ r_s, t_s, so3.exp(w_f) @ r_f, t_f)
        uv, valid = model.project(theta, R @ X + t)
        return (uv - pixel) * jnp.where(valid, weight, 0.0)

    def _args(self, fr):
        s, f = self.sensor, self.frame
        return (fr.rot[s], fr.t[s], fr.R0[s], fr.rot[f], fr.t[f], fr.R0[f],
                fr.intrinsics[self.group], self.points, self.pixels, self.weight)

    def _cols(self, st):
        return jnp.concatenate([pose_cols(st, self.sensor), pose_cols(st, self.frame),
                                intrinsic_cols(st, self.group)], axis=1)

    def residual(self, st, frame):
        model = get_model(st.model)
        s, f = self.sensor, self.frame
        # the board point in the rig frame, then the sensor's pose: the solver's own kernel
        Y = jnp.einsum("nij,nj->ni", frame.R[f], self.points) + frame.t[f]
        kern = partial(res.reprojection_residual, model, "trivial", 1.0)
        return jax.vmap(kern)(frame.intrinsics[self.group], frame.R[s], frame.t[s], Y,
                              self.pixels, self.weight)

    def linearize(self, st, frame):
        """Chain rule through the solver's reprojection kernel: with Y = R_f X + t_f the point
        in the rig frame, the sensor block and intrinsics are the kernel's camera blocks and
        dr/dY its point block; Y's increments give dY/d omega_f = -[R_f X]x J_l(omega_f),
        dY/dt_f = I (`linearize_jacfwd` is the same by jax.jacfwd, for tests)."""
        model = get_model(st.model)
        s, f = self.sensor, self.frame
        Jl = jax.vmap(res.left_jacobian)(frame.rot)
        RfX = jnp.einsum("nij,nj->ni", frame.R[f], self.points)
        Y = RfX + frame.t[f]
        kern = partial(res.reprojection_jacobian, model, "trivial", 1.0, st.intr_cols)
        e, Jc, JY = jax.vmap(kern)(frame.intrinsics[self.group], frame.R[s], Jl[s], frame.t[s], Y,
                                   self.pixels, self.weight)
        # row_j(JY) (-[RfX]x) = (RfX x row_j)^T, then the left Jacobian of the frame's increment
        Jwf = jnp.einsum("nrk,nkl->nrl", jnp.cross(RfX[:, None, :], JY), Jl[f])
        J = jnp.concatenate([Jc[:, :, :6], Jwf, JY, Jc[:, :, 6:]], axis=2)
        return TermBlocks(residual=e, cam_jac=J, cam_cols=self._cols(st))

    def linearize_jacfwd(self, st, frame):
        """`linearize` by jax.jacfwd of the composed residual of one observation (reference)."""
        model = get_model(st.model)
        args = self._args(frame)
        one = lambda *a: self._one(model, *a)  # noqa: E731
        e = jax.vmap(one)(*args)
        Jws, Jts, Jwf, Jtf, Jth = jax.vmap(jax.jacfwd(one, argnums=(0, 1, 3, 4, 6)))(*args)
        cols_k = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        J = jnp.concatenate([Jws, Jts, Jwf, Jtf, Jth[:, :, cols_k]], axis=2)
        return TermBlocks(residual=e, cam_jac=J, cam_cols=self._cols(st))

    def num_conditions(self):
        return 2.0 * jnp.sum(self.weight > 0)

    def support(self, n_img, n_cam):
        w = np.asarray(self.weight) > 0
        img = np.zeros(n_img, bool)
        img[np.asarray(self.sensor)[w]] = True
        img[np.asarray(self.frame)[w]] = True
        grp = np.zeros(n_cam, bool)
        grp[np.asarray(self.group)[w]] = True
        return img, grp


class BaselinePrior(AbstractTerm):
    """Measured lever arms: |C_a - C_b| ~ N(distance, 1 / weight^2) (m) for sensor pose blocks
    (a, b), C = -R^T t the sensor's centre in the rig frame (one row per pair; weight 0: no
    prior, so a rig without a measured lever arm can carry the term and share the compile)."""

    a: Int[Array, " n"]
    b: Int[Array, " n"]
    distance: Float[Array, " n"]
    weight: Float[Array, " n"]

    def _one(self, wa, ta, ra, wb, tb, rb, d, w):
        ca = -(so3.exp(wa) @ ra).T @ ta
        cb = -(so3.exp(wb) @ rb).T @ tb
        dc = ca - cb
        # safe norm: a zero-weight row may join coincident centres; keep its Jacobian finite
        n = jnp.sqrt(jnp.sum(dc * dc) + jnp.finfo(dc.dtype).tiny)
        return ((n - d) * w)[None]

    def _args(self, fr):
        return (fr.rot[self.a], fr.t[self.a], fr.R0[self.a], fr.rot[self.b], fr.t[self.b],
                fr.R0[self.b], self.distance, self.weight)

    def residual(self, st, frame):
        return jax.vmap(self._one)(*self._args(frame))

    def linearize(self, st, frame):
        args = self._args(frame)
        J = jax.vmap(jax.jacfwd(self._one, argnums=(0, 1, 3, 4)))(*args)
        cols = jnp.concatenate([pose_cols(st, self.a), pose_cols(st, self.b)], axis=1)
        return TermBlocks(residual=jax.vmap(self._one)(*args),
                          cam_jac=jnp.concatenate(J, axis=2), cam_cols=cols)

    def num_conditions(self):
        return jnp.sum(self.weight > 0).astype(self.weight.dtype)
