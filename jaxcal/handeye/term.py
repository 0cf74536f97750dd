"""The hand-eye loop-closure term: the robot pose each station's unknowns imply, against the
measured one.

The unknowns are poses of the BundleProblem ("images"): station s's view C_s = cam_from_board
(image `station_img[s]`, seen by the board corners through the problem's ReprojectionTerm),
and two pose blocks that no corner sees, X (image `x_img`) and Y (image `y_img`), declared
through `support`. With R = exp(omega) R0 for every block (omega a left increment):

* eye in hand: X = gripper_from_camera, Y = base_from_board, B^_s = Y C_s^-1 X^-1;
* eye to hand: X = base_from_camera, Y = gripper_from_board, B^_s = X C_s Y^-1;

and the 6 rows of station s are

    r_rot = log(R_Bs^T R_B^s) / sigma_rot  (rad, about the gripper axes),
    r_t   = (t_B^s - t_Bs) / sigma_t       (m, base frame),

the measured robot pose B_s with isotropic noise sigma_rot (rad), sigma_t (m). A station
with weight 0 (`rot_weight = trans_weight = 0`) drops out with the same shapes (outlier
rounds reuse the compiled solve). The rows' Jacobians are jax.jacfwd over the three blocks'
(omega, t) at the current increments.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..ba.terms import AbstractTerm, TermBlocks, pose_cols
from ..geometry import so3


def _inv(R, t):
    return R.T, -R.T @ t


def _mul(a, b):
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def implied_robot_pose(c, x, y, eye_to_hand):
    """B^ = (R, t) from C, X, Y ((R (3, 3), t (3,)) each), see module docstring; eye_to_hand a
    bool or a 0/1 scalar array (traced: both set-ups share one compiled solve)."""
    e2h = _mul(_mul(x, c), _inv(*y))
    e2h_R, e2h_t = e2h
    if isinstance(eye_to_hand, bool):
        return e2h if eye_to_hand else _mul(_mul(y, _inv(*c)), _inv(*x))
    eih_R, eih_t = _mul(_mul(y, _inv(*c)), _inv(*x))
    sel = eye_to_hand > 0.5
    return jnp.where(sel, e2h_R, eih_R), jnp.where(sel, e2h_t, eih_t)


class HandEyeLoopTerm(AbstractTerm):
    """Loop closure of hand-eye stations (see module docstring). robot_R (n, 3, 3), robot_t
    (n, 3) m: measured base_from_gripper; rot_weight (n,) 1/rad, trans_weight (n,) 1/m;
    eye_to_hand: 0.0 or 1.0 (a leaf, so both set-ups run on one compiled solve)."""

    station_img: Int[Array, " n"]
    robot_R: Float[Array, "n 3 3"]
    robot_t: Float[Array, "n 3"]
    rot_weight: Float[Array, " n"]
    trans_weight: Float[Array, " n"]
    eye_to_hand: Float[Array, ""]  # 1.0 eye to hand, 0.0 eye in hand (data, not static)
    x_img: int = eqx.field(static=True)
    y_img: int = eqx.field(static=True)

    def _one(self, wc, tc, rc, wx, tx, rx, wy, ty, ry, bR, bt, sr, st_):
        c = (so3.exp(wc) @ rc, tc)
        x = (so3.exp(wx) @ rx, tx)
        y = (so3.exp(wy) @ ry, ty)
        R, t = implied_robot_pose(c, x, y, self.eye_to_hand)
        return jnp.concatenate([so3.log(bR.T @ R) * sr, (t - bt) * st_])

    def _args(self, fr):
        n = self.station_img.shape[0]
        s = self.station_img

        def rep(a, i):
            return jnp.broadcast_to(a[i], (n,) + a.shape[1:])

        return (fr.rot[s], fr.t[s], fr.R0[s], rep(fr.rot, self.x_img), rep(fr.t, self.x_img),
                rep(fr.R0, self.x_img), rep(fr.rot, self.y_img), rep(fr.t, self.y_img),
                rep(fr.R0, self.y_img), self.robot_R, self.robot_t, self.rot_weight,
                self.trans_weight)

    def residual(self, st, frame):
        return jax.vmap(self._one)(*self._args(frame))

    def linearize(self, st, frame):
        args = self._args(frame)
        J = jax.vmap(jax.jacfwd(self._one, argnums=(0, 1, 3, 4, 6, 7)))(*args)
        n = self.station_img.shape[0]
        blocks = jnp.full((n,), 0, jnp.int32)
        cols = jnp.concatenate([pose_cols(st, self.station_img.astype(jnp.int32)),
                                pose_cols(st, blocks + self.x_img),
                                pose_cols(st, blocks + self.y_img)], axis=1)
        return TermBlocks(residual=jax.vmap(self._one)(*args), cam_jac=jnp.concatenate(J, axis=2),
                          cam_cols=cols)

    def num_conditions(self):
        return 3.0 * jnp.sum(self.rot_weight > 0) + 3.0 * jnp.sum(self.trans_weight > 0)

    def support(self, n_img, n_cam):
        img = np.zeros(n_img, bool)
        img[[self.x_img, self.y_img]] = True
        return img, np.zeros(n_cam, bool)
