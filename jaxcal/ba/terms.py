"""Residual terms of the bundle adjustment: one interface, one class per kind.

A term is an equinox Module holding its data (dynamic leaves) that supplies
* `residual(st, frame) -> (n, r)`: its weighted residual rows (cost 0.5 |.|^2), and
* `linearize(st, frame) -> TermBlocks`: the rows again (the linear model's residual) and their
  Jacobian blocks: with respect to camera-side unknowns at flat columns `cam_cols` and/or to
  one point per row;
* `num_conditions() -> scalar`: how many scalar conditions it adds (the redundancy).
The solver sums every term's blocks into the normal equations, the reduced camera system,
the PCG preconditioner, the predicted reduction and the covariance; adding a term kind
(rig, hand-eye, rotation axis) means writing one class, not editing the solver.

The reprojection term is the one term that couples camera and point unknowns (the point
blocks are eliminated through it: the Schur complement); prior-like terms touch either
camera-side unknowns (any columns: several poses and intrinsics may share a row) or points.
Rotations are solved on increments omega about the start rotation R0: R = exp(omega) R0.
"""

from __future__ import annotations

import abc
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..camera import get_model
from ..geometry import so3
from . import residuals as res
from .data import Frame


class TermBlocks(eqx.Module):
    """A term's rows linearised at a Frame. residual (n, r); cam_jac (n, r, c) at flat
    camera-side columns cam_cols (n, c) (n_c: none); pt_jac (n, r, 3) of point pt_idx (n,);
    pt_support (n,): ray equivalents a row gives its point towards being estimable (a point
    needs 2: two rays, or a 3-D prior)."""

    residual: Float[Array, "n r"]
    cam_jac: Float[Array, "n r c"] | None = None
    cam_cols: Int[Array, "n c"] | None = None
    pt_jac: Float[Array, "n r 3"] | None = None
    pt_idx: Int[Array, " n"] | None = None
    pt_support: Float[Array, " n"] | None = None


class AbstractTerm(eqx.Module):
    """A family of residual rows (see module docstring)."""

    @abc.abstractmethod
    def residual(self, st, frame: Frame) -> Float[Array, "n r"]:
        """Weighted residual rows at `frame` (their squared norm is twice the cost)."""

    @abc.abstractmethod
    def linearize(self, st, frame: Frame) -> TermBlocks:
        """Rows and Jacobian blocks at `frame`."""

    @abc.abstractmethod
    def num_conditions(self) -> Float[Array, ""]:
        """Number of scalar conditions (rows with non-zero weight)."""

    def support(self, n_img: int, n_cam: int) -> tuple[np.ndarray, np.ndarray]:
        """Host side, once per plan: (images (n_img,) bool, groups (n_cam,) bool) whose
        unknowns this term's rows determine without any image observation (pose blocks of a
        rig, hand-eye or rotation-axis term). Default: none."""
        return np.zeros(n_img, bool), np.zeros(n_cam, bool)


def pose_cols(st, image_idx) -> Int[Array, "n 6"]:
    """Flat columns of the (omega, t) unknowns of images `image_idx`."""
    return 6 * image_idx[:, None] + jnp.arange(6, dtype=jnp.int32)


def intrinsic_cols(st, group_idx) -> Int[Array, "n k"]:
    """Flat columns of the intrinsic unknowns of groups `group_idx`."""
    return 6 * st.n_img + st.k * group_idx[:, None] + jnp.arange(st.k, dtype=jnp.int32)


class ReprojectionTerm(AbstractTerm):
    """Observations: point obs_pt[k] seen in image obs_img[k] at pixel obs_pixels[k] (px),
    weight 1 / sigma_px (0 = excluded), robust loss of Ceres (see residuals.py). Cost rows
    e = sqrt(rho / s) r; linear model: Ceres's corrected r_c, J_c. robust: None (the loss
    applies to every observation) or (n_obs,) flags, 0 for observations kept outside the loss
    (control-point markers, which are tested by data snooping instead of down-weighted)."""

    pixels: Float[Array, "n_obs 2"]
    weight: Float[Array, " n_obs"]
    obs_img: Int[Array, " n_obs"]
    obs_pt: Int[Array, " n_obs"]
    obs_grp: Int[Array, " n_obs"]
    obs_cols: Int[Array, "n_obs m"]
    robust: Float[Array, " n_obs"] | None
    loss: str = eqx.field(static=True)
    loss_scale: float = eqx.field(static=True)

    def residual(self, st, frame):
        model = get_model(st.model)
        oi, op = self.obs_img, self.obs_pt
        kern = partial(res.reprojection_residual, model, self.loss, self.loss_scale)
        return jax.vmap(kern)(frame.intrinsics[self.obs_grp], frame.R[oi], frame.t[oi],
                              frame.X[op], self.pixels, self.weight, self.robust)

    def linearize(self, st, frame):
        model = get_model(st.model)
        oi, op = self.obs_img, self.obs_pt
        Jl = jax.vmap(res.left_jacobian)(frame.rot)
        kern = partial(res.reprojection_jacobian, model, self.loss, self.loss_scale, st.intr_cols)
        e, Jc, Jp = jax.vmap(kern)(frame.intrinsics[self.obs_grp], frame.R[oi], Jl[oi],
                                   frame.t[oi], frame.X[op], self.pixels, self.weight,
                                   self.robust)
        support = (self.weight > 0).astype(e.dtype)
        return TermBlocks(residual=e, cam_jac=Jc, cam_cols=self.obs_cols, pt_jac=Jp, pt_idx=op,
                          pt_support=support)

    def num_conditions(self):
        return 2.0 * jnp.sum(self.weight > 0)


class RigViewReprojection(ReprojectionTerm):
    """The reprojection term of a rig problem (`jaxcal.model.rig_layout`): observation k is in
    view (image) obs_img[k], whose pose is composed of pose blocks view_sensor[v] and
    view_frame[v]: R_v = R_s R_f, t_v = R_s t_f + t_s. Camera-side columns per observation:
    the frame's (omega, t), the sensor's (omega, t), the group's intrinsics (m = 12 + k).
    Same kernel as `ReprojectionTerm` at the composed pose, with the chain rule
    d omega_v = R_s J_l(omega_f) d omega_f, dt_v = R_s dt_f (frame) and
    d omega_v = J_l(omega_s) d omega_s, dt_v = -[R_s t_f]x J_l(omega_s) d omega_s + dt_s (sensor)."""

    view_frame: Int[Array, " n_view"]
    view_sensor: Int[Array, " n_view"]

    def _view_poses(self, frame):
        f, s = self.view_frame, self.view_sensor
        Rs, Rf = frame.R[s], frame.R[f]
        tf = frame.t[f]
        return Rs @ Rf, jnp.einsum("nij,nj->ni", Rs, tf) + frame.t[s], Rs, tf

    def residual(self, st, frame):
        model = get_model(st.model)
        oi, op = self.obs_img, self.obs_pt
        Rv, tv, _, _ = self._view_poses(frame)
        kern = partial(res.reprojection_residual, model, self.loss, self.loss_scale)
        return jax.vmap(kern)(frame.intrinsics[self.obs_grp], Rv[oi], tv[oi], frame.X[op],
                              self.pixels, self.weight, self.robust)

    def linearize(self, st, frame):
        model = get_model(st.model)
        oi, op = self.obs_img, self.obs_pt
        Rv, tv, Rs, tf = self._view_poses(frame)
        Jl = jax.vmap(res.left_jacobian)(frame.rot)
        eye = jnp.broadcast_to(jnp.eye(3, dtype=tv.dtype), (oi.shape[0], 3, 3))
        kern = partial(res.reprojection_jacobian, model, self.loss, self.loss_scale, st.intr_cols)
        e, Jc, Jp = jax.vmap(kern)(frame.intrinsics[self.obs_grp], Rv[oi], eye, tv[oi],
                                   frame.X[op], self.pixels, self.weight, self.robust)
        Jw, Jt, Jth = Jc[:, :, :3], Jc[:, :, 3:6], Jc[:, :, 6:]
        Jl_s = Jl[self.view_sensor]
        A_f = Rs @ Jl[self.view_frame]  # (n_view, 3, 3)
        B_s = -so3.hat(jnp.einsum("nij,nj->ni", Rs, tf)) @ Jl_s
        mm = lambda J, A: jnp.einsum("nrj,njk->nrk", J, A[oi])  # noqa: E731
        cam = jnp.concatenate([mm(Jw, A_f), mm(Jt, Rs), mm(Jw, Jl_s) + mm(Jt, B_s), Jt, Jth],
                              axis=2)
        support = (self.weight > 0).astype(e.dtype)
        return TermBlocks(residual=e, cam_jac=cam, cam_cols=self.obs_cols, pt_jac=Jp, pt_idx=op,
                          pt_support=support)


class PointPrior(AbstractTerm):
    """Ground control: point `point_idx[g]` ~ N(xyz[g], diag(1 / weight[g]^2)) (m); weight 0
    on an axis drops it. A point with all three axes weighted is estimable without rays."""

    point_idx: Int[Array, " n_gcp"]
    xyz: Float[Array, "n_gcp 3"]
    weight: Float[Array, "n_gcp 3"]

    def residual(self, st, frame):
        return (frame.X[self.point_idx] - self.xyz) * self.weight

    def linearize(self, st, frame):
        w = self.weight
        return TermBlocks(residual=self.residual(st, frame), pt_jac=jax.vmap(jnp.diag)(w),
                          pt_idx=self.point_idx,
                          pt_support=2.0 * jnp.all(w > 0, axis=1).astype(w.dtype))

    def num_conditions(self):
        return jnp.sum(self.weight > 0)


class CameraPositionPrior(AbstractTerm):
    """GNSS/RTK: projection centre C_i = -R_i^T t_i ~ N(xyz[i], diag(1 / weight[i]^2)) (m),
    one row per image (weight 0: no prior)."""

    xyz: Float[Array, "n_img 3"]
    weight: Float[Array, "n_img 3"]

    def residual(self, st, frame):
        return jax.vmap(res.camera_center_residual)(frame.R, frame.t, self.xyz, self.weight)

    def linearize(self, st, frame):
        def row(w, tt, r0, xyz, wt):
            return res.camera_center_residual(so3.exp(w) @ r0, tt, xyz, wt)

        def jac(w, tt, r0, xyz, wt):
            z = jnp.concatenate([w, tt])
            J = jax.jacfwd(lambda z: row(z[:3], z[3:], r0, xyz, wt))(z)
            return row(w, tt, r0, xyz, wt), J

        e, J = jax.vmap(jac)(frame.rot, frame.t, frame.R0, self.xyz, self.weight)
        cols = pose_cols(st, jnp.arange(st.n_img, dtype=jnp.int32))
        return TermBlocks(residual=e, cam_jac=J, cam_cols=cols)

    def num_conditions(self):
        return jnp.sum(self.weight > 0)


class RigCameraPositionPrior(AbstractTerm):
    """GNSS/RTK on a rig problem's images: image v's projection centre C_v = -R_v^T t_v, with
    R_v = R_s R_f, t_v = R_s t_f + t_s composed of its sensor and frame blocks, ~ N(xyz[v],
    diag(1 / weight[v]^2)) (m); weight 0: no prior. Columns: the frame's and the sensor's
    (omega, t); Jacobian by jax.jacfwd of the composed row."""

    xyz: Float[Array, "n_view 3"]
    weight: Float[Array, "n_view 3"]
    view_frame: Int[Array, " n_view"]
    view_sensor: Int[Array, " n_view"]

    def residual(self, st, frame):
        f, s = self.view_frame, self.view_sensor
        R = frame.R[s] @ frame.R[f]
        t = jnp.einsum("nij,nj->ni", frame.R[s], frame.t[f]) + frame.t[s]
        return jax.vmap(res.camera_center_residual)(R, t, self.xyz, self.weight)

    def linearize(self, st, frame):
        f, s = self.view_frame, self.view_sensor

        def row(z, r0f, r0s, xyz, wt):
            Rf, Rs = so3.exp(z[:3]) @ r0f, so3.exp(z[6:9]) @ r0s
            return res.camera_center_residual(Rs @ Rf, Rs @ z[3:6] + z[9:], xyz, wt)

        def jac(z, r0f, r0s, xyz, wt):
            return row(z, r0f, r0s, xyz, wt), jax.jacfwd(row)(z, r0f, r0s, xyz, wt)

        z = jnp.concatenate([frame.rot[f], frame.t[f], frame.rot[s], frame.t[s]], axis=1)
        e, J = jax.vmap(jac)(z, frame.R0[f], frame.R0[s], self.xyz, self.weight)
        cols = jnp.concatenate([pose_cols(st, f), pose_cols(st, s)], axis=1)
        return TermBlocks(residual=e, cam_jac=J, cam_cols=cols)

    def num_conditions(self):
        return jnp.sum(self.weight > 0)


class IntrinsicPrior(AbstractTerm):
    """Intrinsics of group g ~ N(mean[g], cov[g]) over its free solve columns, as
    sqrt_info[g] (theta[g] - mean[g]) with sqrt_info^T sqrt_info the information matrix on
    the free columns (zero rows and columns elsewhere, all zero for a held group)."""

    mean: Float[Array, "n_cam k"]
    sqrt_info: Float[Array, "n_cam k k"]

    def residual(self, st, frame):
        cols = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        d = frame.intrinsics[:, cols] - self.mean
        return jnp.einsum("gij,gj->gi", self.sqrt_info, d)

    def linearize(self, st, frame):
        cols = intrinsic_cols(st, jnp.arange(st.n_cam, dtype=jnp.int32))
        return TermBlocks(residual=self.residual(st, frame), cam_jac=self.sqrt_info,
                          cam_cols=cols)

    def num_conditions(self):
        return jnp.sum(jnp.any(self.sqrt_info != 0, axis=2))
