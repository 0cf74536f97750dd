"""The dynamic data of a compiled solve, as typed pytrees (equinox Modules).

`ProblemData` is everything `solve`'s compiled core reads: the start values, the reprojection
observations, the free/fixed masks, the prior terms and the plan's index maps. `Unknowns` is
what optimistix iterates on; `Frame` is the full parameter state terms evaluate at.
All arrays float64 (index arrays int32); shapes use the names of `plan.Structure`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..geometry import so3

if TYPE_CHECKING:
    from .terms import ReprojectionTerm


class PlanIndex(eqx.Module):
    """The plan's index maps (see plan.analyze), int32; dump index = size (n_c, n_pt, ...)."""

    obs_img: Int[Array, " n_obs"]
    obs_pt: Int[Array, " n_obs"]
    obs_grp: Int[Array, " n_obs"]
    obs_cols: Int[Array, "n_obs m"]  # flat camera-side columns of each observation
    img_cols: Int[Array, "n_img m"]
    img_grp: Int[Array, " n_img"]
    pair_a: Int[Array, " n_pairs"]  # track pairs, sorted by image pair; padded to whole
    # PAIR_CHUNKs with dump pairs (0, 0) in the dump image pair n_ip
    pair_b: Int[Array, " n_pairs"]
    pair_ip: Int[Array, " n_pairs"]
    ip_a: Int[Array, " n_ip"]  # image pairs
    ip_b: Int[Array, " n_ip"]
    band_perm: Int[Array, " n_band"]  # column order of the banded Cholesky (or empty)
    kept_obs: Int[Array, " n_kobs"]  # observations of points kept on the camera side

    def __getitem__(self, name: str):
        """index["obs_cols"]: the field, the read of the earlier dict (`Plan.index` holds
        the host (numpy) instance, `ProblemData.index` the device one)."""
        return getattr(self, name)


class Unknowns(eqx.Module):
    """The solve's unknowns. rot: angle-axis increments, R = exp(rot) R0 (rad); trans:
    cam_from_world translations (m); intr: the solve columns of each group; pts: world
    points (m). Empty parts are None."""

    rot: Float[Array, "n_img 3"] | None
    trans: Float[Array, "n_img 3"] | None
    intr: Float[Array, "n_cam k"] | None
    pts: Float[Array, "n_pt 3"] | None


class Frame(eqx.Module):
    """Full parameter state at some Unknowns: what residual terms evaluate."""

    intrinsics: Float[Array, "n_cam num_params"]
    R: Float[Array, "n_img 3 3"]  # cam_from_world rotations
    t: Float[Array, "n_img 3"]
    X: Float[Array, "n_pt 3"]
    R0: Float[Array, "n_img 3 3"]  # start rotations (the increments act on them)
    rot: Float[Array, "n_img 3"]  # the increments


class ProblemData(eqx.Module):
    """Dynamic inputs of the compiled core (see module docstring)."""

    intrinsics: Float[Array, "n_cam num_params"]
    quat_wxyz: Float[Array, "n_img 4"]  # unit, cam_from_world
    translation: Float[Array, "n_img 3"]
    points: Float[Array, "n_pt 3"]
    pose_mask: Float[Array, "n_img 6"]  # 1 free, 0 held
    cov_pose_mask: Float[Array, "n_img 6"]
    intr_mask: Float[Array, "n_cam k"]
    point_mask: Float[Array, " n_pt"]
    reprojection: ReprojectionTerm
    priors: tuple  # terms.AbstractTerm instances (camera-only or point-only)
    index: PlanIndex


def intr_cols_array(cols) -> Int[Array, " k"]:
    return jnp.asarray(cols, dtype=jnp.int32)


def initial_unknowns(st, data: ProblemData) -> Unknowns:
    dtype = data.translation.dtype
    intr = data.intrinsics[:, intr_cols_array(st.intr_cols)] if st.k else None
    return Unknowns(rot=jnp.zeros((st.n_img, 3), dtype), trans=data.translation, intr=intr,
                    pts=data.points)


def frame(st, y: Unknowns, data: ProblemData) -> Frame:
    """The full parameter state at y."""
    intr = data.intrinsics
    if y.intr is not None:
        intr = intr.at[:, intr_cols_array(st.intr_cols)].set(y.intr)
    R0 = so3.matrix_from_quat(data.quat_wxyz)
    R = so3.exp(y.rot) @ R0
    return Frame(intrinsics=intr, R=R, t=y.trans, X=y.pts, R0=R0, rot=y.rot)


def solution(st, y: Unknowns, data: ProblemData) -> dict:
    """The problem's parameters at y: intrinsics, unit quat_wxyz, translation, points."""
    fr = frame(st, y, data)
    qn = so3.quat_multiply(so3.quat_from_axis_angle(y.rot), data.quat_wxyz)
    q = qn / jnp.linalg.norm(qn, axis=-1, keepdims=True)
    return dict(intrinsics=fr.intrinsics, quat_wxyz=q, translation=fr.t, points=fr.X)
