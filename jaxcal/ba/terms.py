"""Residual terms of the bundle adjustment: one interface, one class per kind.

A term is an equinox Module holding its data (dynamic leaves) that supplies
* `residual(st, frame) -> (n, r)`: its weighted residual rows (cost 0.5 |.|^2), and
* `linearize(st, frame) -> TermBlocks`: the rows again (the linear model's residual) and their
  Jacobian blocks: with respect to camera-side unknowns at flat columns `cam_cols` and/or to
  one point per row;
* `num_conditions() -> scalar`: how many scalar conditions it adds (the redundancy).
A new term need write neither `residual` nor `linearize`: it declares the unknown blocks of
its rows (`blocks() -> Blocks`: per-row pose, intrinsic-group and point indices) and one
row's residual from their values (`row(k, RowValues)`); both methods follow by vmap over the
rows and `jax.jacfwd` in the blocks' tangent space (see `AbstractTerm`). The built-in terms
declare theirs too and keep hand-written linearisations for speed; the tests compare the two.
The solver sums every term's blocks into the normal equations, the reduced camera system,
the PCG preconditioner, the predicted reduction and the covariance; adding a term kind
(rig, hand-eye, rotation axis) means writing one class, not editing the solver.

The reprojection term is the one term whose camera-point coupling is eliminated through the
Schur complement (the points' 3 x 3 blocks). A term whose rows couple a point to another
point, or to a camera-side block (a scale bar between two targets, a target on a camera
station), keeps its points instead: `analyze` moves every point such a term declares from
the eliminated side to the camera side (`Structure.kept_points`, Ceres's ordering rule that
eliminated blocks are independent), where any coupling is assembled; the reprojection rows of
those points then enter as camera-side rows too. A term that does not declare its blocks
and returns camera-side and point Jacobians from a hand-written `linearize` is refused when
the solve is built (the plan cannot know which points to keep).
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

from ..camera import CameraModel, get_model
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


class Blocks(eqx.Module):
    """The unknown blocks each row of a term touches, as per-row index arrays (n,) (int), one
    array per block of a row: `poses` pose-block indices (6 unknowns each: omega, t on the
    manifold R = exp(omega) R0), `intrinsics` intrinsic-group indices (the group's solve
    columns, `Structure.intr_cols`), `points` point indices (3 unknowns each, world m). A
    row over two points, or over a point and a camera-side block, keeps those points on the
    camera side (module docstring)."""

    poses: tuple = ()
    intrinsics: tuple = ()
    points: tuple = ()

    @property
    def num_rows(self) -> int:
        return (self.poses + self.intrinsics + self.points)[0].shape[0]


class Pose(eqx.Module):
    """A pose block's value in one row: cam_from_world rotation R (3, 3), translation t (3,)
    (m); batched over the rows (*batch) before the vmap hands one row to `row`."""

    R: Float[Array, "*batch 3 3"]
    t: Float[Array, "*batch 3"]

    @property
    def centre(self) -> Float[Array, " 3"]:
        """Projection centre C = -R^T t (world, m)."""
        return -(self.R.T @ self.t)


class Intrinsics(eqx.Module):
    """An intrinsic block's value in one row: the group's camera model, its full parameter
    vector `params` (model order) and `solved`, the entries at `Structure.intr_cols` (the
    unknowns of the solve, in that order)."""

    model: CameraModel = eqx.field(static=True)
    params: Float[Array, "*batch num_params"]
    solved: Float[Array, "*batch k"]

    def project(self, point_cam):
        """(pixels (2,), valid) of a camera-frame point (`CameraModel.project`)."""
        return self.model.project(self.params, point_cam)


class RowValues(eqx.Module):
    """The values one row of a term sees, in the order of its `Blocks`: `poses` (`Pose`s),
    `intrinsics` (`Intrinsics`), `points` (world, m, one (3,) per point block) and `point`,
    the first of them (None without a point block)."""

    poses: tuple
    intrinsics: tuple
    point: Float[Array, "*batch 3"] | None
    points: tuple = ()


class AbstractTerm(eqx.Module):
    """A family of residual rows (see module docstring).

    A term is written as its residual: `blocks()` declares the unknown blocks each row
    touches and `row(k, values)` gives row k's residual (r,) from their values; `residual` and
    `linearize` follow (vmap over the rows; the Jacobian by `jax.jacfwd` in the tangent space
    of the blocks, Ceres's AutoDiffCostFunction). A term may instead, or as well, override
    `residual` and `linearize` by hand (for speed); then `blocks` and `row` serve as its
    reference. A row over two points, or over a camera-side and a point block (outside the
    reprojection term), keeps its points on the camera side (`keeps_points`).
    """

    # True only for the reprojection term: the solver assembles its camera-point cross
    # blocks (W) and eliminates the points through them
    eliminates_points = False

    def __check_init__(self):
        _check_blocks(self)

    def blocks(self) -> Blocks | None:
        """The unknown blocks of each row (`Blocks`); None: the term does not declare them and
        overrides `residual` and `linearize`."""
        return None

    def row(self, k, values: RowValues) -> Float[Array, " r"]:
        """Weighted residual (r,) (or a scalar) of row k at the values of its blocks; k is a
        traced row index: read per-row data as self.field[k]."""
        raise NotImplementedError(f"{type(self).__name__}.row(k, values) is not written: a term "
                                  "declares blocks() and row(), or overrides residual and "
                                  "linearize.")

    def row_loss(self, k) -> tuple[str, float, Float[Array, ""] | None]:
        """(loss, scale, flag) of row k: the Ceres robust loss applied to its residual
        (`residuals.robust_residual`; flag 0 takes the row out of it, None: no flag).
        Default: no loss."""
        return "trivial", 1.0, None

    def point_support(self) -> Float[Array, " n"] | None:
        """Ray equivalents each row gives its point towards being estimable (`TermBlocks`);
        None: none (the point still needs two rays)."""
        return None

    def residual(self, st, frame: Frame) -> Float[Array, "n r"]:
        """Weighted residual rows at `frame` (their squared norm is twice the cost)."""
        b = _declared(self)
        model = get_model(st.model)
        cols = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        values = RowValues(
            poses=tuple(Pose(R=frame.R[i], t=frame.t[i]) for i in b.poses),
            intrinsics=tuple(Intrinsics(model=model, params=frame.intrinsics[g],
                                        solved=frame.intrinsics[g][:, cols])
                             for g in b.intrinsics),
            point=frame.X[b.points[0]] if b.points else None,
            points=tuple(frame.X[p] for p in b.points))

        def one(k, v):
            loss, scale, flag = self.row_loss(k)
            return res.robust_residual(loss, scale, jnp.atleast_1d(self.row(k, v)), flag)

        return jax.vmap(one)(jnp.arange(b.num_rows), values)

    def linearize(self, st, frame: Frame) -> TermBlocks:
        """Rows and Jacobian blocks at `frame`."""
        b = _declared(self)
        model = get_model(st.model)
        cols = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        z = jnp.concatenate([jnp.concatenate([frame.rot[i], frame.t[i]], 1) for i in b.poses]
                            + [frame.intrinsics[g][:, cols] for g in b.intrinsics]
                            + [frame.X[p] for p in b.points], axis=1)
        base = (tuple(frame.R0[i] for i in b.poses), tuple(frame.intrinsics[g] for g in b.intrinsics))

        def values(z, base):
            poses = tuple(Pose(R=so3.exp(z[6 * j:6 * j + 3]) @ r0, t=z[6 * j + 3:6 * j + 6])
                          for j, r0 in enumerate(base[0]))
            o, k = 6 * len(poses), cols.shape[0]
            intr = tuple(Intrinsics(model=model, params=p.at[cols].set(z[o + k * j:o + k * j + k]),
                                    solved=z[o + k * j:o + k * j + k]) for j, p in enumerate(base[1]))
            o += k * len(intr)
            pts = tuple(z[o + 3 * j:o + 3 * j + 3] for j in range(len(b.points)))
            return RowValues(poses=poses, intrinsics=intr, point=pts[0] if pts else None,
                             points=pts)

        def one(k, z, base):
            def f(z):
                r = jnp.atleast_1d(self.row(k, values(z, base)))
                return r, r

            J, r = jax.jacfwd(f, has_aux=True)(z)
            loss, scale, flag = self.row_loss(k)
            if loss != "trivial":
                r, A = res.corrector(loss, scale, r, flag)  # Ceres's corrected r_c, J_c = A J
                J = A @ J
            return r, J

        e, J = jax.vmap(one)(jnp.arange(b.num_rows), z, base)
        cam = [pose_cols(st, i.astype(jnp.int32)) for i in b.poses]
        cam += [intrinsic_cols(st, g.astype(jnp.int32)) for g in b.intrinsics]
        if keeps_points(self):  # every block on the camera side: one camera-side row
            cam += [kept_point_cols(st, p.astype(jnp.int32)) for p in b.points]
            return TermBlocks(residual=e, cam_jac=J, cam_cols=jnp.concatenate(cam, axis=1))
        n_cam = J.shape[2] - 3 * len(b.points)
        pt = self.point_support()
        return TermBlocks(
            residual=e,
            cam_jac=J[:, :, :n_cam] if cam else None,
            cam_cols=jnp.concatenate(cam, axis=1) if cam else None,
            pt_jac=J[:, :, n_cam:] if b.points else None,
            pt_idx=b.points[0] if b.points else None,
            pt_support=(None if not b.points else
                        jnp.zeros(b.num_rows, e.dtype) if pt is None else pt))

    @abc.abstractmethod
    def num_conditions(self) -> Float[Array, ""]:
        """Number of scalar conditions (rows with non-zero weight)."""

    def support(self, n_img: int, n_cam: int) -> tuple[np.ndarray, np.ndarray]:
        """Host side, once per plan: (images (n_img,) bool, groups (n_cam,) bool) whose
        unknowns this term's rows determine without any image observation (pose blocks of a
        rig, hand-eye or rotation-axis term). Default: none."""
        return np.zeros(n_img, bool), np.zeros(n_cam, bool)


def _declared(term: AbstractTerm) -> Blocks:
    b = term.blocks()
    if b is None:
        raise NotImplementedError(f"{type(term).__name__} declares no blocks(): a term declares "
                                  "blocks() and row(), or overrides residual and linearize.")
    return b


def _check_blocks(term: AbstractTerm) -> None:
    """Refuse, when the term is built, blocks the normal equations cannot take (one line:
    what, and why)."""
    if type(term).blocks is AbstractTerm.blocks:
        return
    name = type(term).__name__
    b = eqx.filter_eval_shape(lambda t: t.blocks(), term)
    if b is None:
        return
    if not isinstance(b, Blocks):
        raise TypeError(f"{name}.blocks() must return a jaxcal.ba.terms.Blocks, got "
                        f"{type(b).__name__}.")
    idx = b.poses + b.intrinsics + b.points
    if not idx:
        raise ValueError(f"{name}.blocks() declares no unknown block: a row must touch a pose, "
                         "an intrinsic group or a point.")
    shapes = {tuple(a.shape) for a in idx}
    if len(shapes) > 1 or len(next(iter(shapes))) != 1 or not all(
            jnp.issubdtype(a.dtype, jnp.integer) for a in idx):
        raise ValueError(f"{name}.blocks() must give one integer index array (n,) per block, all "
                         f"of one length n (the rows); got shapes {sorted(shapes)}.")
    if len(b.points) > 1 and term.eliminates_points:
        raise ValueError(f"{name} eliminates points but couples {len(b.points)} points in one "
                         "row; the Schur complement eliminates one point per row.")


def keeps_points(term) -> bool:
    """Whether `term`'s rows couple a point to another block outside the Schur elimination
    (two points, or a point and a camera-side block), so its points are kept on the camera
    side (`Structure.kept_points`)."""
    if term.eliminates_points or type(term).blocks is AbstractTerm.blocks:
        return False
    b = eqx.filter_eval_shape(lambda t: t.blocks(), term)
    return b is not None and bool(b.points) and (len(b.points) > 1 or bool(b.poses or b.intrinsics))


def declared_points(term) -> np.ndarray:
    """Host side: the point indices a point-keeping term's rows touch (empty otherwise)."""
    if not keeps_points(term):
        return np.zeros(0, np.int64)
    return np.unique(np.concatenate([np.asarray(p, np.int64).reshape(-1)
                                     for p in term.blocks().points]))


def kept_point_cols(st, point_idx) -> Int[Array, "n 3"]:
    """Flat camera-side columns (X, Y, Z) of kept points `point_idx`; the dump column n_c
    for a point that is eliminated (not in `st.kept_points`)."""
    n = len(st.kept_points)
    if not n:
        return jnp.full((point_idx.shape[0], 3), st.n_c, jnp.int32)
    kept = jnp.asarray(st.kept_points, jnp.int32)
    j = jnp.clip(jnp.searchsorted(kept, point_idx), 0, n - 1)
    base = st.kept_col0 + 3 * j.astype(jnp.int32)
    cols = base[:, None] + jnp.arange(3, dtype=jnp.int32)
    return jnp.where((kept[j] == point_idx)[:, None], cols, st.n_c)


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

    eliminates_points = True

    def blocks(self):
        return Blocks(poses=(self.obs_img,), intrinsics=(self.obs_grp,), points=(self.obs_pt,))

    def row(self, k, v):
        pose = v.poses[0]
        uv, valid = v.intrinsics[0].project(pose.R @ v.point + pose.t)
        return (uv - self.pixels[k]) * jnp.where(valid, self.weight[k], 0.0)

    def row_loss(self, k):
        return self.loss, self.loss_scale, None if self.robust is None else self.robust[k]

    def point_support(self):
        return (self.weight > 0).astype(self.weight.dtype)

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
        return TermBlocks(residual=e, cam_jac=Jc, cam_cols=self.obs_cols, pt_jac=Jp, pt_idx=op,
                          pt_support=self.point_support())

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

    def blocks(self):
        oi = self.obs_img
        return Blocks(poses=(self.view_frame[oi], self.view_sensor[oi]),
                      intrinsics=(self.obs_grp,), points=(self.obs_pt,))

    def row(self, k, v):
        f, s = v.poses
        view = Pose(R=s.R @ f.R, t=s.R @ f.t + s.t)
        return ReprojectionTerm.row(self, k, RowValues(poses=(view,), intrinsics=v.intrinsics,
                                                       point=v.point))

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
        return TermBlocks(residual=e, cam_jac=cam, cam_cols=self.obs_cols, pt_jac=Jp, pt_idx=op,
                          pt_support=self.point_support())


class PointPrior(AbstractTerm):
    """Ground control: point `point_idx[g]` ~ N(xyz[g], diag(1 / weight[g]^2)) (m); weight 0
    on an axis drops it. A point with all three axes weighted is estimable without rays."""

    point_idx: Int[Array, " n_gcp"]
    xyz: Float[Array, "n_gcp 3"]
    weight: Float[Array, "n_gcp 3"]

    def blocks(self):
        return Blocks(points=(self.point_idx,))

    def row(self, k, v):
        return (v.point - self.xyz[k]) * self.weight[k]

    def point_support(self):
        return 2.0 * jnp.all(self.weight > 0, axis=1).astype(self.weight.dtype)

    def residual(self, st, frame):
        return (frame.X[self.point_idx] - self.xyz) * self.weight

    def linearize(self, st, frame):
        return TermBlocks(residual=self.residual(st, frame),
                          pt_jac=jax.vmap(jnp.diag)(self.weight), pt_idx=self.point_idx,
                          pt_support=self.point_support())

    def num_conditions(self):
        return jnp.sum(self.weight > 0)


class CameraPositionPrior(AbstractTerm):
    """GNSS/RTK: projection centre C_i = -R_i^T t_i ~ N(xyz[i], diag(1 / weight[i]^2)) (m),
    one row per image (weight 0: no prior)."""

    xyz: Float[Array, "n_img 3"]
    weight: Float[Array, "n_img 3"]

    def blocks(self):
        return Blocks(poses=(jnp.arange(self.xyz.shape[0], dtype=jnp.int32),))

    def row(self, k, v):
        return res.camera_center_residual(v.poses[0].R, v.poses[0].t, self.xyz[k], self.weight[k])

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

    def blocks(self):
        return Blocks(poses=(self.view_frame, self.view_sensor))

    def row(self, k, v):
        f, s = v.poses
        return res.camera_center_residual(s.R @ f.R, s.R @ f.t + s.t, self.xyz[k], self.weight[k])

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

    def blocks(self):
        return Blocks(intrinsics=(jnp.arange(self.mean.shape[0], dtype=jnp.int32),))

    def row(self, k, v):
        return self.sqrt_info[k] @ (v.intrinsics[0].solved - self.mean[k])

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
