"""Residual terms of the rotation-axis adjustment (`jaxcal.ba.terms.AbstractTerm`s).

Unknowns, all pose blocks of one BundleProblem (`adjust.py` builds it):
* image 0, B = cam_from_board_0: the board pose at position 0 (the first position); its
  corners are the problem's own reprojection observations (Rz(0) = I);
* image 1, A = axis_from_camera: x_axis = R_A x_cam + t_A, its z axis the rotation axis, its
  origin a point on it. Rotating A about its own z or sliding it along z leaves every
  prediction unchanged: with the left increment R = exp(omega) R0 these are exactly omega_z
  and t_z of the block, held by `Refine(fixed_pose_dofs=((1, 2), (1, 5)))`, leaving the axis's
  4 DOF (direction 2, point 2);
* images 2 .. K (one per position k = 1 .. K-1): theta_k as a pose block whose rotation is
  Rz(theta_k) = exp(omega_z e_z) Rz(theta0_k): only omega_z is free (the other five held),
  so theta_k = theta0_k + omega_z exactly, and the term reads the block's rotation matrix
  itself as Rz(theta_k).
The board at position k: cam_from_board_k = inv(A) Rz(theta_k) A B, i.e.
x_cam = R_A^T (Rz_k (R_A (R_B p + t_B) + t_A) - t_A). Board corners p are points held fixed.

`AxisReprojectionTerm` has one row pair per corner seen at positions 1 .. K-1: the composed
projection through the camera model (intrinsics group 0; their columns are in the rows, so
`--refine-intrinsics` frees them), weight 1 / sigma_px. `EncoderPrior` has one row per
position k >= 1: wrap(theta_k - (enc_k - enc_0)) / sigma (rad): the encoder's zero is
position 0's reading.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..camera import get_model
from ..geometry import so3
from ..ba.residuals import left_jacobian
from ..ba.terms import AbstractTerm, TermBlocks, intrinsic_cols, pose_cols

BOARD0, AXIS = 0, 1  # image indices of B and A; position k >= 1 is image 1 + k


def board_from_blocks(Rb, tb, Ra, ta, Rk):
    """cam_from_board_k = inv(A) Rk A B as (R, t)."""
    R = Ra.T @ Rk @ Ra @ Rb
    t = Ra.T @ (Rk @ (Ra @ tb + ta) - ta)
    return R, t


def _block(frame, i):
    return frame.rot[i], frame.t[i], frame.R0[i]


class AxisReprojectionTerm(AbstractTerm):
    """Corner obs_pt[n] seen at pixel pixels[n] (px) at the position of theta block
    obs_img[n] (image 1 + k), weight (1 / sigma_px; 0 excluded). See module docstring."""

    pixels: jax.Array  # (n, 2)
    weight: jax.Array  # (n,)
    obs_img: jax.Array  # (n,) int32
    obs_pt: jax.Array  # (n,) int32

    @staticmethod
    def _point(zp, rb, ra, rk, X):
        """x_cam of board point X at zp = (omega_B, t_B, omega_A, t_A, omega_k) (15,)."""
        Rb, Ra, Rk = so3.exp(zp[0:3]) @ rb, so3.exp(zp[6:9]) @ ra, so3.exp(zp[12:15]) @ rk
        R, t = board_from_blocks(Rb, zp[3:6], Ra, zp[9:12], Rk)
        return R @ X + t

    def _args(self, st, frame):
        n = self.obs_img.shape[0]
        rep = lambda a: jnp.broadcast_to(a, (n,) + a.shape)  # noqa: E731
        zp = jnp.concatenate([frame.rot[BOARD0], frame.t[BOARD0], frame.rot[AXIS], frame.t[AXIS]])
        k = self.obs_img
        return (rep(frame.intrinsics[0]), jnp.concatenate([rep(zp), frame.rot[k]], axis=1),
                rep(frame.R0[BOARD0]), rep(frame.R0[AXIS]), frame.R0[k], frame.X[self.obs_pt],
                self.pixels, self.weight)

    def residual(self, st, frame):
        model = get_model(st.model)

        def one(intr, zp, rb, ra, rk, X, px, w):
            uv, valid = model.project(intr, self._point(zp, rb, ra, rk, X))
            return (uv - px) * jnp.where(valid, w, 0.0)

        return jax.vmap(one)(*self._args(st, frame))

    def linearize(self, st, frame):
        model = get_model(st.model)
        icols = jnp.asarray(st.intr_cols, dtype=jnp.int32)

        def one(intr, zp, rb, ra, rk, X, px, w):
            # chain rule: the model's Jacobian (intrinsics, point) times the geometry's,
            # written out (left perturbations R -> exp(phi) R, then the left Jacobian of the
            # solver's increment, R = exp(omega) R0)
            Rb, Ra = so3.exp(zp[0:3]) @ rb, so3.exp(zp[6:9]) @ ra
            Rk = so3.exp(zp[12:15]) @ rk
            tb, ta = zp[3:6], zp[9:12]
            pb = Rb @ X
            y = pb + tb  # camera frame at position 0
            ay = Ra @ y
            v = Rk @ (ay + ta)  # axis frame, turned
            xc = Ra.T @ (v - ta)
            M = Ra.T @ Rk @ Ra
            G = jnp.concatenate([
                -M @ so3.hat(pb) @ left_jacobian(zp[0:3]), M,
                (-Ra.T @ Rk @ so3.hat(ay) + Ra.T @ so3.hat(v - ta)) @ left_jacobian(zp[6:9]),
                Ra.T @ Rk - Ra.T, -Ra.T @ so3.hat(v) @ left_jacobian(zp[12:15])], axis=1)

            def proj(q, p):
                return model.project(intr.at[icols].set(q), p)[0]

            Ji, Jx = jax.jacfwd(proj, argnums=(0, 1))(intr[icols], xc)
            uv, valid = model.project(intr, xc)
            ww = jnp.where(valid, w, 0.0)
            J = jnp.concatenate([Jx @ G, jnp.zeros((2, 3), xc.dtype), Ji], axis=1)
            return (uv - px) * ww, J * ww

        e, J = jax.vmap(one)(*self._args(st, frame))
        n = self.obs_img.shape[0]
        b = pose_cols(st, jnp.full((n,), BOARD0, jnp.int32))
        a = pose_cols(st, jnp.full((n,), AXIS, jnp.int32))
        cols = jnp.concatenate([b, a, pose_cols(st, self.obs_img),
                                intrinsic_cols(st, jnp.zeros((n,), jnp.int32))], axis=1)
        return TermBlocks(residual=e, cam_jac=J, cam_cols=cols)

    def num_conditions(self):
        return 2.0 * jnp.sum(self.weight > 0)

    def support(self, n_img, n_cam):
        img = np.zeros(n_img, bool)
        img[AXIS] = True
        img[np.asarray(self.obs_img)] = True
        return img, np.zeros(n_cam, bool)


def block_angle(R):
    """theta of a block's rotation Rz(theta) (rad)."""
    return jnp.arctan2(R[1, 0], R[0, 0])


class EncoderPrior(AbstractTerm):
    """theta of block image[j] ~ N(angle[j], 1 / weight[j]^2) (rad), residual wrapped to
    (-pi, pi]; weight 0: no prior (the same compiled solve with and without encoder angles)."""

    image: jax.Array  # (m,) int32
    angle: jax.Array  # (m,)
    weight: jax.Array  # (m,) 1 / sigma (1/rad)

    def _row(self, w, r0, a, s):
        R = so3.exp(w) @ r0
        c, sn = jnp.cos(a), jnp.sin(a)
        # R Rz(-a): its angle is wrap(theta - a)
        d = jnp.arctan2(R[1, 0] * c - R[0, 0] * sn, R[0, 0] * c + R[1, 0] * sn)
        return (d * s)[None]

    def residual(self, st, frame):
        i = self.image
        return jax.vmap(self._row)(frame.rot[i], frame.R0[i], self.angle, self.weight)

    def linearize(self, st, frame):
        i = self.image
        e, J = jax.vmap(lambda w, r0, a, s: (self._row(w, r0, a, s),
                                            jax.jacfwd(self._row)(w, r0, a, s)))(
            frame.rot[i], frame.R0[i], self.angle, self.weight)
        J = jnp.concatenate([J, jnp.zeros_like(J)], axis=2)  # (m, 1, 6): omega, t
        return TermBlocks(residual=e, cam_jac=J, cam_cols=pose_cols(st, i))

    def num_conditions(self):
        return jnp.sum(self.weight > 0).astype(self.angle.dtype)

    def support(self, n_img, n_cam):
        img = np.zeros(n_img, bool)
        img[np.asarray(self.image)] = True
        return img, np.zeros(n_cam, bool)


class MountedReprojectionTerm(AbstractTerm):
    """A camera turning with the stage ("mounted", intrinsic group 1) sees a static large board
    at position k: mounted_k_from_large = T inv(A) Rz(theta_k)^T A L, with T = mounted_from_watcher
    (block t_img), A = axis_from_watcher (block AXIS), L = watcher_from_large (block l_img) and
    theta_k the position's block theta_img[n] (has_theta[n] = 0 at position 0: Rz = I, and the
    row's theta columns, set to A's, carry zeros). Weight 1 / sigma_px (0 excluded)."""

    pixels: jax.Array  # (n, 2)
    points: jax.Array  # (n, 3) large board frame
    weight: jax.Array  # (n,)
    theta_img: jax.Array  # (n,) int32
    has_theta: jax.Array  # (n,) float 0/1
    t_img: jax.Array  # (n,) int32
    l_img: jax.Array  # (n,) int32

    @staticmethod
    def _pm(zT, rT, zA, rA, zK, rK, zL, rL, has, X):
        RT, RA, RL = so3.exp(zT[:3]) @ rT, so3.exp(zA[:3]) @ rA, so3.exp(zL[:3]) @ rL
        Rk = jnp.where(has > 0, so3.exp(zK[:3]) @ rK, jnp.eye(3, dtype=X.dtype))
        pw = RL @ X + zL[3:]
        pa = Rk.T @ (RA @ pw + zA[3:])
        return RT @ (RA.T @ (pa - zA[3:])) + zT[3:]

    def _args(self, frame):
        def z(i):
            return jnp.concatenate([frame.rot[i], frame.t[i]], axis=1)

        n = self.t_img.shape[0]
        A = jnp.full((n,), AXIS, jnp.int32)
        return (z(self.t_img), frame.R0[self.t_img], z(A), frame.R0[A], z(self.theta_img),
                frame.R0[self.theta_img], z(self.l_img), frame.R0[self.l_img], self.has_theta, self.points)

    def residual(self, st, frame):
        model = get_model(st.model)

        def one(intr, *a):
            *g, px, w = a
            uv, valid = model.project(intr, self._pm(*g))
            return (uv - px) * jnp.where(valid, w, 0.0)

        n = self.t_img.shape[0]
        intr = jnp.broadcast_to(frame.intrinsics[1], (n, frame.intrinsics.shape[1]))
        return jax.vmap(one)(intr, *self._args(frame), self.pixels, self.weight)

    def linearize(self, st, frame):
        model = get_model(st.model)
        icols = jnp.asarray(st.intr_cols, dtype=jnp.int32)

        def one(intr, zT, rT, zA, rA, zK, rK, zL, rL, has, X, px, w):
            def r(q, zT, zA, zK, zL):
                p = self._pm(zT, rT, zA, rA, zK, rK, zL, rL, has, X)
                return model.project(intr.at[icols].set(q), p)[0]

            Jq, JT, JA, JK, JL = jax.jacfwd(r, argnums=(0, 1, 2, 3, 4))(intr[icols], zT, zA, zK, zL)
            uv, valid = model.project(intr, self._pm(zT, rT, zA, rA, zK, rK, zL, rL, has, X))
            ww = jnp.where(valid, w, 0.0)
            J = jnp.concatenate([JT, JA, JK * has, JL, Jq], axis=1)
            return (uv - px) * ww, J * ww

        n = self.t_img.shape[0]
        intr = jnp.broadcast_to(frame.intrinsics[1], (n, frame.intrinsics.shape[1]))
        e, J = jax.vmap(one)(intr, *self._args(frame), self.pixels, self.weight)
        A = jnp.full((n,), AXIS, jnp.int32)
        cols = jnp.concatenate([pose_cols(st, self.t_img), pose_cols(st, A), pose_cols(st, self.theta_img),
                                pose_cols(st, self.l_img), intrinsic_cols(st, jnp.ones((n,), jnp.int32))], axis=1)
        return TermBlocks(residual=e, cam_jac=J, cam_cols=cols)

    def num_conditions(self):
        return 2.0 * jnp.sum(self.weight > 0)

    def support(self, n_img, n_cam):
        img = np.zeros(n_img, bool)
        img[AXIS] = True
        img[np.asarray(self.t_img)] = True
        img[np.asarray(self.l_img)] = True
        img[np.asarray(self.theta_img)[np.asarray(self.has_theta) > 0]] = True
        grp = np.zeros(n_cam, bool)
        grp[1] = True
        return img, grp
