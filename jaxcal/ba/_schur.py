"""The structure-exploiting optimistix solve: Schur-complement descent, Ceres-like trust region.

`SchurLM` is an `optx.AbstractGaussNewton`: optimistix keeps the loop, accept/reject
bookkeeping, termination and RESULTS; our `SchurDescent` builds the block normal equations
once per accepted step (`query`) and solves the damped reduced camera system for every trial
(`step`); the trust region's predicted reduction comes from those blocks, so optimistix's
linearisation of the residuals is never formed. Pinned to optimistix 0.1.0: `SchurLM`
re-implements `AbstractGaussNewton.step` (without `jax.linearize`) on the private
`_GaussNewtonState`.

Unknowns (a dict y with only the non-empty leaves):
  intr (n_fc, k)   free intrinsic columns of the free groups
  rot (n_fi, 3)    angle-axis increments: R = exp(rot) R0 for the free images
  trans (n_fi, 3)  cam_from_world translations of the free images
  pts (n_fp, 3)    free points
Camera-side flat order: [pose slot i: (rot, trans)]*n_fi, then [group slot g: k]*n_fc.
Every index array lives in `v` (dynamic): the compiled solve holds no big constants.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from equinox.internal import ω
from optimistix._misc import (  # pinned optimistix==0.1.0
    cauchy_termination,
    filter_cond,
    sum_squares,
    tree_full_like,
    tree_where,
)
from optimistix._solver.gauss_newton import _GaussNewtonState

from ..camera import get_model
from ..geometry import so3
from . import residuals as res
from ._layout import PAIR_CHUNK, Static

# termination reasons (besides optimistix RESULTS)
REASON_RUNNING, REASON_FTOL, REASON_GTOL, REASON_XTOL, REASON_RADIUS, REASON_NONFINITE = range(6)
REASON_NAMES = {
    REASON_RUNNING: "max_steps",
    REASON_FTOL: "converged",
    REASON_GTOL: "converged",
    REASON_XTOL: "converged",
    REASON_RADIUS: "converged",
    REASON_NONFINITE: "nonfinite",
}
REASON_MESSAGES = {
    REASON_RUNNING: "maximum number of steps reached",
    REASON_FTOL: "relative cost decrease below ftol",
    REASON_GTOL: "gradient max-norm below gtol",
    REASON_XTOL: "step and residual change below xtol (optimistix Cauchy test)",
    REASON_RADIUS: "trust region radius below 1e-32: no further decrease possible",
    REASON_NONFINITE: ("non-finite cost or step: the normal equations are singular or the "
                       "residuals overflow; check the datum (gauge) and weakly observed "
                       "parameters, or use method='lm'"),
}
MIN_DIAGONAL, MAX_DIAGONAL = 1e-6, 1e32  # Ceres LM diagonal clamp
MAX_RADIUS, MIN_RADIUS = 1e16, 1e-32
PCG_DEBUG = False


def _segsum(data, idx, n):
    return jax.ops.segment_sum(data, idx, num_segments=n + 1)[:n]


# Tiny batched products as broadcast-and-sum: XLA CPU lowers the equivalent einsums to
# batched dots that are 2x slower at these sizes (measured on synthetic-250: 300k 9x3x3).
def _bmm(A, B):
    """einsum('nik,nkl->nil') for a small contracted k."""
    return sum(A[:, :, k, None] * B[:, None, k, :] for k in range(A.shape[2]))


def _btb(A, B):
    """einsum('nri,nrj->nij') (A^T B per item) for a small row count r."""
    return sum(A[:, r, :, None] * B[:, r, None, :] for r in range(A.shape[1]))


def _bmv(A, x):
    """einsum('nri,ni->nr'), unrolled: XLA CPU's reduce over a small inner axis is ~2x
    slower (measured at 1.5M observations: 86 -> 52 ms)."""
    return sum(A[:, :, i] * x[:, None, i] for i in range(A.shape[2]))


def _btv(A, e):
    """einsum('nri,nr->ni'), unrolled (117 -> 60 ms at 1.5M observations)."""
    return sum(A[:, r, :] * e[:, r, None] for r in range(A.shape[1]))


def _btv_reduce(A, e):
    """einsum('nri,nr->ni') as a reduction: for freshly computed A (the Jacobian kernel's
    output), where the unrolled form lets XLA fuse, and so recompute, the kernel into every
    consumer (normal_blocks +95 ms at 1.5M observations)."""
    return jnp.sum(A * e[:, :, None], axis=1)


def scan_segment_sum(fn, idx, seg, num_segments, chunk=512, sorted_=False):
    """sum_k fn(idx[k]) into segments seg[k], in cache-sized chunks (lax.scan), so the
    per-item blocks are never materialised all at once. idx: tuple of int arrays (gathered by
    fn), seg: int array; padded in-graph to whole chunks with a dump segment."""
    n = seg.shape[0]
    pad = (-n) % chunk
    idx = tuple(jnp.pad(i, (0, pad)) for i in idx)
    seg = jnp.pad(seg, (0, pad), constant_values=num_segments)
    xs = tuple(i.reshape(-1, chunk) for i in idx) + (seg.reshape(-1, chunk),)
    struct = jax.eval_shape(fn, *(i[:chunk] for i in idx))

    def body(acc, x):
        *ii, sg = x
        return acc.at[sg].add(fn(*ii), indices_are_sorted=sorted_), None

    acc0 = jnp.zeros((num_segments + 1,) + struct.shape[1:], struct.dtype)
    acc, _ = jax.lax.scan(body, acc0, xs)
    return acc[:-1]


def _to_flat(st: Static, v, per_obs):
    """Sum per-observation camera-side rows (N, m) into the flat camera vector (n_c,):
    first per image (row segment sum, fast), then a small scatter through img_cols."""
    per_img = jax.ops.segment_sum(per_obs, v["obs_img"], num_segments=st.n_img)
    return _segsum(per_img.reshape(-1), v["img_cols"].reshape(-1), st.n_c)


def unpack(st: Static, y, v):
    """Full (intrinsics, R (n_img,3,3), t, X) from the free unknowns y and the values v."""
    intr = v["intrinsics"]
    if "intr" in y:
        cols = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        intr = intr.at[v["free_groups"][:, None], cols[None, :]].set(y["intr"])
    R = so3.matrix_from_quat(v["quat_wxyz"])
    t = v["translation"]
    if "rot" in y:
        fi = v["free_images"]
        R = R.at[fi].set(so3.exp(y["rot"]) @ R[fi])
        t = t.at[fi].set(y["trans"])
    X = v["points"]
    if "pts" in y:
        X = X.at[v["free_points"]].set(y["pts"])
    return intr, R, t, X


def initial_y(st: Static, v):
    y = {}
    if st.n_fc and st.k:
        cols = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        y["intr"] = v["intrinsics"][v["free_groups"][:, None], cols[None, :]]
    if st.n_fi:
        y["rot"] = jnp.zeros((st.n_fi, 3), v["translation"].dtype)
        y["trans"] = v["translation"][v["free_images"]]
    if st.n_fp:
        y["pts"] = v["points"][v["free_points"]]
    return y


def residual_fn(st: Static, y, v):
    """Residual pytree {obs (N,2), gcp (G,3), pos (n_img,3), intr (n_fc,k)}; cost 0.5 |.|^2."""
    model = get_model(st.model)
    intr, R, t, X = unpack(st, y, v)
    oi, op = v["obs_img"], v["obs_pt"]
    kern = partial(res.reprojection_residual, model, st.loss, st.loss_scale)
    out = {"obs": jax.vmap(kern)(intr[v["obs_grp"]], R[oi], t[oi], X[op], v["obs_pixels"],
                                 v["obs_weight"])}
    if st.n_gcp:
        out["gcp"] = (X[v["gcp_point"]] - v["gcp_xyz"]) * v["gcp_weight"]
    if st.has_pos_prior:
        out["pos"] = jax.vmap(res.camera_center_residual)(R, t, v["pos_xyz"], v["pos_weight"])
    if st.has_intr_prior:
        cols = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        fg = v["free_groups"]
        d = intr[fg][:, cols] - v["intr_prior_mean"][fg][:, cols]
        out["intr"] = jnp.einsum("gij,gj->gi", v["intr_prior_sqrt_info"], d)
    return out


def cost_of(r):
    return 0.5 * sum_squares(r)


# ------------------------------------------------------------------------ normal equations


def normal_blocks(st: Static, y, v, pose_mask):
    """Block normal equations at y (undamped), as a dict: W = Jc^T Jp per observation
    (N, m, 3), U_img = sum Jc^T Jc per image (n_img, m, m), point blocks V (n_fp, 3, 3),
    gradients gc (n_c,) and gp (n_fp, 3), the camera diagonal diag_c, prior blocks Hpos /
    Hintr, the camera mask cmask, the estimable-point flags `active` and gmax = |g|_inf.
    The per-observation Jacobians themselves are not returned (nor kept in the loop)."""
    model = get_model(st.model)
    dtype = v["translation"].dtype
    intr, R, t, X = unpack(st, y, v)
    n_c, m, k = st.n_c, st.m, st.k
    Jl = jnp.broadcast_to(jnp.eye(3, dtype=dtype), (st.n_img, 3, 3))
    if "rot" in y:
        Jl = Jl.at[v["free_images"]].set(jax.vmap(res.left_jacobian)(y["rot"]))
    kern = partial(res.reprojection_jacobian, model, st.loss, st.loss_scale, st.intr_cols)
    cmask = jnp.concatenate([pose_mask.reshape(-1), jnp.ones(k * st.n_fc, dtype)])
    cmask_ext = jnp.concatenate([cmask, jnp.zeros(1, dtype)])
    ofp = v["obs_fp"]
    n_fp = st.n_fp
    # points seen by fewer than two weighted rays (and no GCP) are held: not estimable
    cnt = _segsum(((v["obs_weight"] > 0) & (ofp < n_fp)).astype(dtype), ofp, n_fp)
    if st.n_gcp:
        cnt = cnt + _segsum(2.0 * jnp.all(v["gcp_weight"] > 0, axis=1).astype(dtype),
                            v["gcp_fp"], n_fp)
    active = cnt >= 2
    active_ext = jnp.concatenate([active, jnp.zeros(1, bool)])

    oi, op = v["obs_img"], v["obs_pt"]
    e, Jc, Jp = jax.vmap(kern)(intr[v["obs_grp"]], R[oi], Jl[oi], t[oi], X[op],
                               v["obs_pixels"], v["obs_weight"])
    Jc = Jc * cmask_ext[v["obs_cols"]][:, None, :]
    Jp = Jp * active_ext[ofp][:, None, None].astype(dtype)
    gc = _to_flat(st, v, _btv_reduce(Jc, e))
    diag_c = _to_flat(st, v, jnp.sum(Jc * Jc, axis=1))
    gp = _segsum(_btv_reduce(Jp, e), ofp, n_fp)
    V = _segsum(_btb(Jp, Jp), ofp, n_fp)

    def gram(i):
        J = Jc[i]
        return J[:, 0, :, None] * J[:, 0, None, :] + J[:, 1, :, None] * J[:, 1, None, :]

    U_img = scan_segment_sum(gram, (jnp.arange(st.n_obs),), oi, st.n_img)
    W = _btb(Jc, Jp)
    if st.n_gcp:
        wg = v["gcp_weight"]
        rg = (X[v["gcp_point"]] - v["gcp_xyz"]) * wg
        gfp = v["gcp_fp"]
        V = V + _segsum(jax.vmap(jnp.diag)(wg * wg), gfp, n_fp)
        gp = gp + _segsum(wg * rg, gfp, n_fp)
    V = jnp.where(active[:, None, None], V, jnp.eye(3, dtype=dtype))
    gp = jnp.where(active[:, None], gp, 0.0)

    Hpos = jnp.zeros((st.n_fi, 6, 6), dtype)
    if st.has_pos_prior and st.n_fi:
        fi = v["free_images"]
        R0 = so3.matrix_from_quat(v["quat_wxyz"])[fi]

        def pos_res(w, tt, r0, xyz, wt):
            return res.camera_center_residual(so3.exp(w) @ r0, tt, xyz, wt)

        def pos_jac(w, tt, r0, xyz, wt):
            J = jax.jacfwd(lambda z: pos_res(z[:3], z[3:], r0, xyz, wt))(jnp.concatenate([w, tt]))
            return pos_res(w, tt, r0, xyz, wt), J

        ep, Jpos = jax.vmap(pos_jac)(y["rot"], y["trans"], R0, v["pos_xyz"][fi], v["pos_weight"][fi])
        Jpos = Jpos * pose_mask[:, None, :]
        Hpos = jnp.einsum("nri,nrj->nij", Jpos, Jpos)
        gpos = jnp.einsum("nri,nr->ni", Jpos, ep).reshape(-1)
        gc = gc.at[: 6 * st.n_fi].add(gpos)
        diag_c = diag_c.at[: 6 * st.n_fi].add(jnp.einsum("nii->ni", Hpos).reshape(-1))
    Hintr = jnp.zeros((st.n_fc, k, k), dtype)
    if st.has_intr_prior:
        L = v["intr_prior_sqrt_info"]
        cidx = jnp.asarray(st.intr_cols, dtype=jnp.int32)
        fg = v["free_groups"]
        ei = jnp.einsum("gij,gj->gi", L, intr[fg][:, cidx] - v["intr_prior_mean"][fg][:, cidx])
        Hintr = jnp.einsum("gri,grj->gij", L, L)
        gc = gc.at[6 * st.n_fi:].add(jnp.einsum("gri,gr->gi", L, ei).reshape(-1))
        diag_c = diag_c.at[6 * st.n_fi:].add(jnp.einsum("gii->gi", Hintr).reshape(-1))

    # The per-observation Jacobians are not kept: every later product needs only
    # W = Jc^T Jp (N, m, 3) and the per-image camera blocks U_img = sum Jc^T Jc (n_img, m, m).
    blocks = dict(W=W, gc=gc, gp=gp, V=V, diag_c=diag_c, cmask=cmask, Hpos=Hpos,
                  Hintr=Hintr, active=active, U_img=U_img)
    gmax = jnp.max(jnp.abs(gc)) if n_c else jnp.zeros((), dtype)
    if n_fp:
        gmax = jnp.maximum(gmax, jnp.max(jnp.abs(gp)))
    blocks["gmax"] = gmax
    return blocks


def _flat_camera_step(st: Static, y_diff):
    """The camera-side part of a y-shaped step as the flat (n_c,) vector (`split_step`'s
    inverse)."""
    parts = []
    if st.n_fi:
        parts.append(jnp.concatenate([y_diff["rot"], y_diff["trans"]], 1).reshape(-1))
    if st.n_fc and st.k:
        parts.append(y_diff["intr"].reshape(-1))
    return jnp.concatenate(parts)


def model_reduction(st: Static, blocks, v, y_diff):
    """Predicted cost change g^T d + d^T H d / 2 of the step y_diff under the (undamped)
    block normal equations the step was solved on: H = J^T J with the corrected (robust)
    residuals and Jacobians, GCP, position and intrinsic priors included. Equals
    0.5 (|r + J d|^2 - |r|^2), Ceres's model cost change, without a Jacobian product."""
    dtype = v["translation"].dtype
    pred = jnp.zeros((), dtype)
    if st.n_c:
        dc = _flat_camera_step(st, y_diff) * blocks["cmask"]
        dc_ext = jnp.concatenate([dc, jnp.zeros(1, dtype)])
        dci = dc_ext[v["img_cols"]]  # (n_img, m)
        quad = jnp.sum(dci * jnp.einsum("nij,nj->ni", blocks["U_img"], dci))
        if st.has_pos_prior and st.n_fi:
            d6 = dc[: 6 * st.n_fi].reshape(st.n_fi, 6)
            quad = quad + jnp.sum(d6 * jnp.einsum("nij,nj->ni", blocks["Hpos"], d6))
        if st.has_intr_prior and st.n_fc:
            dk = dc[6 * st.n_fi:].reshape(st.n_fc, st.k)
            quad = quad + jnp.sum(dk * jnp.einsum("gij,gj->gi", blocks["Hintr"], dk))
        pred = pred + blocks["gc"] @ dc + 0.5 * quad
    if st.n_fp:
        dp = jnp.where(blocks["active"][:, None], y_diff["pts"], 0.0)
        quad = jnp.sum(dp * jnp.einsum("pij,pj->pi", blocks["V"], dp))
        if st.n_c:
            dp_ext = jnp.concatenate([dp, jnp.zeros((1, 3), dtype)])
            cross = jnp.sum(dc_ext[v["obs_cols"]] * _bmv(blocks["W"], dp_ext[v["obs_fp"]]))
            quad = quad + 2.0 * cross
        pred = pred + jnp.sum(blocks["gp"] * dp) + 0.5 * quad
    return pred


def damped_model_reduction(st: Static, blocks, y_diff, lam):
    """`model_reduction` for a step that solves the damped system (H + lam D) d = -g exactly
    (the Cholesky paths): then d^T H d = -g^T d - lam d^T D d, so the predicted change is
    (g^T d - lam d^T D d) / 2, from the step alone (O(unknowns), not O(observations)).
    D is the Marquardt diagonal of `schur_step`; held columns and points have d = 0."""
    dtype = blocks["gc"].dtype
    pred = jnp.zeros((), dtype)
    if st.n_c:
        dc = _flat_camera_step(st, y_diff) * blocks["cmask"]
        Dc = jnp.clip(blocks["diag_c"], MIN_DIAGONAL, MAX_DIAGONAL)
        pred = pred + 0.5 * (blocks["gc"] @ dc - lam * jnp.sum(Dc * dc * dc))
    if st.n_fp:
        dp = jnp.where(blocks["active"][:, None], y_diff["pts"], 0.0)
        Dp = jnp.clip(jnp.einsum("pii->pi", blocks["V"]), MIN_DIAGONAL, MAX_DIAGONAL)
        pred = pred + 0.5 * (jnp.sum(blocks["gp"] * dp) - lam * jnp.sum(Dp * dp * dp))
    return pred


def _scatter_blocks(st, blocks_, rows, cols):
    """Dense (n_c, n_c) from (n, m, m) blocks placed at flat rows (n, m) x cols (n, m)."""
    n = st.n_c + 1
    idx = (rows[:, :, None] * n + cols[:, None, :]).reshape(-1)
    out = jax.ops.segment_sum(blocks_.reshape(-1), idx, num_segments=n * n)
    return out.reshape(n, n)[:-1, :-1]


def _block_diag_prior(st, Hpos, Hintr):
    dtype = Hpos.dtype
    out = jnp.zeros((st.n_c, st.n_c), dtype)
    if st.has_pos_prior and st.n_fi:
        i = jnp.arange(st.n_fi)[:, None, None] * 6
        r = i + jnp.arange(6)[None, :, None]
        c = i + jnp.arange(6)[None, None, :]
        out = out.at[r, c].add(Hpos)
    if st.has_intr_prior and st.n_fc:
        k = st.k
        g = 6 * st.n_fi + jnp.arange(st.n_fc)[:, None, None] * k
        out = out.at[g + jnp.arange(k)[None, :, None], g + jnp.arange(k)[None, None, :]].add(Hintr)
    return out


def inv3(A):
    """Closed-form inverse of a batch of 3x3 matrices."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    co = jnp.stack([
        jnp.stack([e * i - f * h, c * h - b * i, b * f - c * e], -1),
        jnp.stack([f * g - d * i, a * i - c * g, c * d - a * f], -1),
        jnp.stack([d * h - e * g, b * g - a * h, a * e - b * d], -1)], -2)
    det = a * co[..., 0, 0] + b * co[..., 1, 0] + c * co[..., 2, 0]
    return co / det[..., None, None]


def schur_matrix(st: Static, blocks, v, lam, Vinv, band=False):
    """Dense reduced camera matrix S = U + lam D_c - W V^-1 W^T (+ I on held columns).

    Camera-pair-level assembly: per track pair (a, b) with image(a) <= image(b) the block
    Z_a W_b^T (Z = W V^-1, per observation), summed per image pair by a sorted segment sum,
    then one small scatter of the image-pair blocks (and their transposes) into S.
    band=True (st.band > 0): S's block-tridiagonal blocks in the order v["band_perm"] instead,
    see `_band_blocks`."""
    W = blocks["W"]
    ofp = v["obs_fp"]
    Vinv_ext = jnp.concatenate([Vinv, jnp.zeros((1, 3, 3), Vinv.dtype)])
    Z = _bmm(W, Vinv_ext[ofp])

    def pair_block(a, b):
        Za, Wb = Z[a], W[b]
        return sum(Za[:, :, None, j] * Wb[:, None, :, j] for j in range(3))

    def self_block(i):
        Zi, Wi = Z[i], W[i]
        return sum(Zi[:, :, None, j] * Wi[:, None, :, j] for j in range(3))

    # per image: U - sum_a Z_a W_a^T (each observation with itself, no pair gathers)
    D_img = blocks["U_img"] - scan_segment_sum(self_block, (jnp.arange(st.n_obs),),
                                               v["obs_img"], st.n_img)
    ic = v["img_cols"]
    if st.n_ip:
        Bip = scan_segment_sum(pair_block, (v["pair_a"], v["pair_b"]), v["pair_ip"], st.n_ip,
                               chunk=PAIR_CHUNK, sorted_=True)
        ca, cb = ic[v["ip_a"]], ic[v["ip_b"]]
        off = (v["ip_a"] != v["ip_b"])[:, None, None]  # same-image pairs hold both orders
        vals = jnp.concatenate([D_img, -Bip, -jnp.where(off, jnp.swapaxes(Bip, 1, 2), 0.0)])
        rows, cols = jnp.concatenate([ic, ca, cb]), jnp.concatenate([ic, cb, ca])
    else:
        vals, rows, cols = D_img, ic, ic
    if band:
        return _band_blocks(st, blocks, v, lam, vals, rows, cols)
    S = _scatter_blocks(st, vals, rows, cols)
    S = S + _block_diag_prior(st, blocks["Hpos"], blocks["Hintr"])
    Dc = jnp.clip(blocks["diag_c"], MIN_DIAGONAL, MAX_DIAGONAL)
    return S + jnp.diag(lam * Dc + (1.0 - blocks["cmask"]))


def schur_step(st: Static, blocks, v, lam):
    """Solve the damped normal equations by eliminating the points; returns (dc, dp, ok)."""
    dtype = blocks["gc"].dtype
    cols, ofp = v["obs_cols"], v["obs_fp"]
    W = blocks["W"]
    V = blocks["V"]
    Dp = jnp.clip(jnp.einsum("pii->pi", V), MIN_DIAGONAL, MAX_DIAGONAL)
    Vd = V + lam * jax.vmap(jnp.diag)(Dp)
    Vinv = inv3(Vd)
    zero3 = jnp.zeros((1, 3), dtype)
    gp = blocks["gp"]
    q = jnp.einsum("pij,pj->pi", Vinv, gp)
    q_ext = jnp.concatenate([q, zero3])
    Wq = _to_flat(st, v, _bmv(W, q_ext[ofp]))
    b = -(blocks["gc"] - Wq)
    if st.n_c == 0:
        dc = b
    elif st.linear_solver == "cholesky":
        if st.band:
            D, B = schur_matrix(st, blocks, v, lam, Vinv, band=True)
            dc = _band_solve(st, D, B, v["band_perm"], b)
        else:
            S = schur_matrix(st, blocks, v, lam, Vinv)
            L = jnp.linalg.cholesky(S)
            dc = jax.scipy.linalg.cho_solve((L, True), b)
    else:
        dc = _pcg_solve(st, blocks, v, lam, Vinv, b)
    dc = dc * blocks["cmask"]
    dc_ext = jnp.concatenate([dc, jnp.zeros(1, dtype)])
    z = _segsum(_btv(W, dc_ext[cols]), ofp, st.n_fp)
    dp = -jnp.einsum("pij,pj->pi", Vinv, gp + z)
    dp = jnp.where(blocks["active"][:, None], dp, 0.0)
    return dc, dp


def _band_blocks(st: Static, blocks, v, lam, vals, rows, cols):
    """Scatter the (n, m, m) blocks `vals` at flat rows x cols, the priors and the damped
    diagonal straight into block-tridiagonal storage in the order perm = v["band_perm"]:
    D (nb, bs, bs) diagonal blocks (padding: identity), B (nb, bs, bs) with B[k] = S_{k+1,k}
    (B[nb-1] = 0). Entries above the block diagonal are dropped (S is symmetric)."""
    bs, n = st.band, st.n_c
    nb = -(-n // bs)
    dtype = vals.dtype
    perm = v["band_perm"]
    inv = jnp.full(n + 1, -1, jnp.int32).at[perm].set(jnp.arange(n, dtype=jnp.int32))
    r = [jnp.broadcast_to(rows[:, :, None], vals.shape).reshape(-1)]
    c = [jnp.broadcast_to(cols[:, None, :], vals.shape).reshape(-1)]
    x = [vals.reshape(-1)]
    if st.has_pos_prior and st.n_fi:
        i = jnp.arange(st.n_fi)[:, None, None] * 6
        r.append(jnp.broadcast_to(i + jnp.arange(6)[None, :, None], (st.n_fi, 6, 6)).reshape(-1))
        c.append(jnp.broadcast_to(i + jnp.arange(6)[None, None, :], (st.n_fi, 6, 6)).reshape(-1))
        x.append(blocks["Hpos"].reshape(-1))
    if st.has_intr_prior and st.n_fc:
        k = st.k
        g = 6 * st.n_fi + jnp.arange(st.n_fc)[:, None, None] * k
        r.append(jnp.broadcast_to(g + jnp.arange(k)[None, :, None], (st.n_fc, k, k)).reshape(-1))
        c.append(jnp.broadcast_to(g + jnp.arange(k)[None, None, :], (st.n_fc, k, k)).reshape(-1))
        x.append(blocks["Hintr"].reshape(-1))
    Dc = jnp.clip(blocks["diag_c"], MIN_DIAGONAL, MAX_DIAGONAL)
    r.append(jnp.arange(n))
    c.append(jnp.arange(n))
    x.append(lam * Dc + (1.0 - blocks["cmask"]))
    r = jnp.concatenate([a.astype(jnp.int32) for a in r])
    c = jnp.concatenate([a.astype(jnp.int32) for a in c])
    pr, pc = inv[r], inv[c]
    kr, kc = pr // bs, pc // bs
    within = (pr % bs) * bs + pc % bs
    nd = nb * bs * bs
    slot = jnp.where(kr == kc, kr * bs * bs + within, nd + kc * bs * bs + within)
    slot = jnp.where((pr < 0) | (pc < 0) | (kr < kc) | (kr > kc + 1), 2 * nd, slot)
    out = jax.ops.segment_sum(jnp.concatenate(x), slot, num_segments=2 * nd + 1)
    D = out[:nd].reshape(nb, bs, bs)
    B = out[nd:2 * nd].reshape(nb, bs, bs)
    pad = nb * bs - n
    D = D + jax.vmap(jnp.diag)(jnp.pad(jnp.zeros(n, dtype), (0, pad), constant_values=1.0)
                               .reshape(nb, bs))
    return D, B


def _band_solve(st: Static, D, B, perm, b):
    """Solve S x = b with S block tridiagonal in the column order `perm` (blocks D, B from
    `_band_blocks`): block Cholesky and the two triangular sweeps as scans."""
    bs, n = st.band, st.n_c
    nb = -(-n // bs)
    pad = nb * bs - n
    S = D
    tri = jax.scipy.linalg.solve_triangular

    def fac(Lsub, x):
        Dk, Bk = x
        Lkk = jnp.linalg.cholesky(Dk - Lsub @ Lsub.T, symmetrize_input=False)
        Lnext = tri(Lkk, Bk.T, lower=True).T  # B_k L_kk^-T
        return Lnext, (Lkk, Lnext)

    _, (Ld, Ls) = jax.lax.scan(fac, jnp.zeros((bs, bs), S.dtype), (D, B))
    bp = jnp.pad(b[perm], (0, pad)).reshape(nb, bs)
    Ls_prev = jnp.concatenate([jnp.zeros((1, bs, bs), S.dtype), Ls[:-1]])  # L_{k,k-1}

    def fwd(yprev, x):
        Lkk, Lkm, bk = x
        yk = tri(Lkk, bk - Lkm @ yprev, lower=True)
        return yk, yk

    _, yb = jax.lax.scan(fwd, jnp.zeros(bs, S.dtype), (Ld, Ls_prev, bp))

    def bwd(xnext, x):
        Lkk, Lnk, yk = x  # L_{k+1,k}
        xk = tri(Lkk, yk - Lnk.T @ xnext, lower=True, trans=1)
        return xk, xk

    _, xb = jax.lax.scan(bwd, jnp.zeros(bs, S.dtype), (Ld, Ls, yb), reverse=True)
    return jnp.zeros(n, S.dtype).at[perm].set(xb.reshape(-1)[:n])


def _pcg_solve(st, blocks, v, lam, Vinv, b):
    """Implicit-Schur PCG with a Schur-Jacobi preconditioner; stops at |r| <= eta |b|."""
    dtype = b.dtype
    cols, ofp = v["obs_cols"], v["obs_fp"]
    W, U_img, ic = blocks["W"], blocks["U_img"], v["img_cols"]
    n_c, n_fi, n_fc, k, m = st.n_c, st.n_fi, st.n_fc, st.k, st.m
    Dc = jnp.clip(blocks["diag_c"], MIN_DIAGONAL, MAX_DIAGONAL)
    diag_extra = lam * Dc + (1.0 - blocks["cmask"])
    Vinv_ext = jnp.concatenate([Vinv, jnp.zeros((1, 3, 3), dtype)])
    Hpos, Hintr = blocks["Hpos"], blocks["Hintr"]

    def matvec(x):
        # S x = U x + (lam D + held) x + priors - sum W V^-1 W^T x
        xe = jnp.concatenate([x, jnp.zeros(1, dtype)])
        xi = xe[ic]  # (n_img, m)
        out = _segsum(jnp.einsum("nij,nj->ni", U_img, xi).reshape(-1), ic.reshape(-1), n_c)
        z = _segsum(_btv(W, xe[cols]), ofp, st.n_fp)
        qz = jnp.einsum("pij,pj->pi", Vinv, z)
        qz_ext = jnp.concatenate([qz, jnp.zeros((1, 3), dtype)])
        out = out - _to_flat(st, v, _bmv(W, qz_ext[ofp]))
        out = out + diag_extra * x
        if st.has_pos_prior and n_fi:
            out = out.at[: 6 * n_fi].add(
                jnp.einsum("nij,nj->ni", Hpos, x[: 6 * n_fi].reshape(n_fi, 6)).reshape(-1))
        if st.has_intr_prior and n_fc:
            out = out.at[6 * n_fi:].add(
                jnp.einsum("gij,gj->gi", Hintr, x[6 * n_fi:].reshape(n_fc, k)).reshape(-1))
        return out

    # Schur-Jacobi: diagonal blocks of S from each observation's own contribution
    Z = jnp.einsum("nik,nkl->nil", W, Vinv_ext[ofp])

    def self_block(i):
        Zi, Wi = Z[i], W[i]
        return sum(Zi[:, :, None, j] * Wi[:, None, :, j] for j in range(3))

    obs = (jnp.arange(st.n_obs),)
    Q_img = U_img - scan_segment_sum(self_block, obs, v["obs_img"], st.n_img)
    de = diag_extra
    # per image -> per free pose / free group (fixed images fall into the dump slots)
    img_fi = v["img_fi"]
    Pp = _segsum(Q_img[:, :6, :6], img_fi, n_fi) + Hpos
    Pp = Pp + jax.vmap(jnp.diag)(de[: 6 * n_fi].reshape(n_fi, 6))
    Pi = _segsum(Q_img[:, 6:, 6:], v["img_fc"], n_fc) + Hintr
    Pi = Pi + jax.vmap(jnp.diag)(de[6 * n_fi:].reshape(n_fc, k))
    if st.merged_blocks:
        gs = v["img_group_slot"]
        Pc = _segsum(Q_img[:, :6, 6:], img_fi, n_fi)
        M = jnp.concatenate([jnp.concatenate([Pp, Pc], 2),
                             jnp.concatenate([jnp.swapaxes(Pc, 1, 2), Pi[gs]], 2)], 1)
        Minv = jnp.linalg.inv(M)

        def precond(r):
            rp = r[: 6 * n_fi].reshape(n_fi, 6)
            ri = r[6 * n_fi:].reshape(n_fc, k)[gs]
            z = jnp.einsum("nij,nj->ni", Minv, jnp.concatenate([rp, ri], 1))
            zi = jnp.zeros((n_fc, k), dtype).at[gs].set(z[:, 6:])
            return jnp.concatenate([z[:, :6].reshape(-1), zi.reshape(-1)])
    else:
        Ppi = jnp.linalg.inv(Pp)
        Pii = jnp.linalg.inv(Pi) if n_fc else Pi

        def precond(r):
            zp = jnp.einsum("nij,nj->ni", Ppi, r[: 6 * n_fi].reshape(n_fi, 6)).reshape(-1)
            zi = jnp.einsum("gij,gj->gi", Pii, r[6 * n_fi:].reshape(n_fc, k)).reshape(-1)
            return jnp.concatenate([zp, zi])

    # Ceres's LM forcing (Nash & Sofer): stop when i (Q_i - Q_{i-1}) / Q_i < eta, with the
    # quadratic model Q(x) = x^T S x / 2 - b^T x = -x^T (b + r) / 2; or when |r| <= eta |b|.
    bnorm = jnp.sqrt(b @ b)
    eta = st.pcg_eta

    def cond(c):
        it, x, r, z, p, rz, q0, done = c
        return (it < st.pcg_max_iter) & ~done

    def body(c):
        it, x, r, z, p, rz, q0, done = c
        Ap = matvec(p)
        pAp = p @ Ap
        ok = pAp > 0
        alpha = jnp.where(ok, rz / jnp.where(ok, pAp, 1.0), 0.0)
        x = x + alpha * p
        r = r - alpha * Ap
        z = precond(r)
        rz_new = r @ z
        beta = rz_new / jnp.where(rz != 0, rz, 1.0)
        q1 = -0.5 * (x @ (b + r))
        it = it + 1
        zeta = it * (q1 - q0) / jnp.where(q1 != 0, q1, -1.0)
        done = ~ok | (zeta < eta) | (jnp.sqrt(r @ r) <= eta * bnorm)
        return it, x, r, z, z + beta * p, rz_new, q1, done

    z0 = precond(b)
    zero = jnp.zeros((), dtype)
    init = (jnp.array(0), jnp.zeros_like(b), b, z0, z0, b @ z0, zero, bnorm == 0)
    its, x, r, *_ = jax.lax.while_loop(cond, body, init)
    if PCG_DEBUG:
        jax.debug.print("pcg its {i} |r|/|b| {q}", i=its, q=jnp.sqrt(r @ r) / bnorm)
    return x


def split_step(st: Static, dc, dp):
    """Flat camera step + point step -> pytree shaped like y."""
    out = {}
    if st.n_fc and st.k:
        out["intr"] = dc[6 * st.n_fi:].reshape(st.n_fc, st.k)
    if st.n_fi:
        pose = dc[: 6 * st.n_fi].reshape(st.n_fi, 6)
        out["rot"], out["trans"] = pose[:, :3], pose[:, 3:]
    if st.n_fp:
        out["pts"] = dp
    return out


# ------------------------------------------------------------------- optimistix components


class SchurDescent(optx.AbstractDescent):
    """Damped Gauss-Newton step through the Schur complement (Marquardt diagonal damping:
    lambda = 1 / (initial_radius * step_size), D = clip(diag(J^T J), 1e-6, 1e32))."""

    st: Static = eqx.field(static=True)
    v: dict

    def _query(self, y, reason):
        b = normal_blocks(self.st, y, self.v, self.v["pose_mask"])
        b["reason"] = reason
        return b

    def init(self, y, f_info_struct):
        struct = eqx.filter_eval_shape(self._query, y, jnp.array(0))
        return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), struct)

    def query(self, y, f_info, state):
        return self._query(y, state["reason"])

    def step(self, step_size, state):
        st = self.st
        if st.method == "gn":
            lam = jnp.zeros((), state["gc"].dtype)
        else:
            lam = 1.0 / (st.initial_radius * step_size)
        dc, dp = schur_step(st, state, self.v, lam)
        return split_step(st, dc, dp), optx.RESULTS.successful


class CeresTrustRegion(optx.AbstractSearch):
    """Ceres's LM radius schedule on optimistix's search interface: accept when the gain ratio
    exceeds 1e-3; on success radius /= max(1/3, 1 - (2 rho - 1)^3), on failure radius /= nu,
    nu *= 2. `step_size` is radius / initial_radius."""

    min_relative_decrease: float = 1e-3
    max_step_size: float = 1e12
    pred: jax.Array | None = None  # model cost change of the trial (set by SchurLM)


    def init(self, y, f_info_struct):
        return (jnp.array(1.0), jnp.array(2.0))

    def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
        step_size, nu = state
        if self.pred is None:
            raise ValueError("CeresTrustRegion needs the model's predicted cost change (pred)")
        pred = self.pred
        actual = f_eval_info.as_min() - f_info.as_min()
        ok = jnp.isfinite(actual) & jnp.isfinite(pred) & (pred < 0)
        ratio = jnp.where(ok, actual / jnp.where(ok, pred, -1.0), -1.0)
        accept = first_step | (ok & (ratio > self.min_relative_decrease))
        grow = 1.0 / jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
        new_step = jnp.where(accept, jnp.minimum(step_size * grow, self.max_step_size),
                             step_size / nu)
        new_step = jnp.where(first_step, step_size, new_step)
        new_nu = jnp.where(accept, 2.0, 2.0 * nu)
        return new_step, accept, optx.RESULTS.successful, (new_step, new_nu)


def _no_verbose(**kwargs):
    return None


def _print_step(step, accepted, cost, step_norm, lam):
    print(f"  iter {int(step):4d}  cost {float(cost):.6e}  {'accepted' if accepted else 'rejected'}"
          f"  |next step| {float(step_norm):.3e}  lambda {float(lam):.3e}", flush=True)


class SchurLM(optx.AbstractGaussNewton):
    """Levenberg-Marquardt (or Gauss-Newton) with the Schur descent, plus Ceres's stopping
    rules: relative cost decrease < ftol, gradient max-norm < gtol, minimum radius."""

    rtol: float
    atol: float
    norm: Callable
    descent: SchurDescent
    search: optx.AbstractSearch
    verbose: Callable
    st: Static = eqx.field(static=True)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        # as optx.AbstractGaussNewton.init, with a residual-only FunctionInfo (see `step`)
        f_info = optx.FunctionInfo.Residual(tree_full_like(f_struct, 0))
        return _GaussNewtonState(
            first_step=jnp.array(True), y_eval=y, search_state=self.search.init(y, None),
            f_info=f_info, aux=tree_full_like(aux_struct, 0),
            descent_state=self.descent.init(y, None), terminate=jnp.array(False),
            result=optx.RESULTS.successful, num_steps=jnp.array(0),
            num_accepted_steps=jnp.array(0), num_steps_since_acceptance=jnp.array(0))

    def _gauss_newton_step(self, fn, y, args, state):
        """optx.AbstractGaussNewton.step (0.1.0) without its `jax.linearize` of fn: the
        descent builds its own Jacobian blocks, and the gain ratio's predicted reduction
        comes from those blocks (`model_reduction`), so a linearisation would only cost
        time and hold every per-observation intermediate in the loop state. `fn` itself is
        untouched (optimistix's implicit adjoint still differentiates it)."""
        f_eval, aux_eval = fn(state.y_eval, args)
        f_eval_info = optx.FunctionInfo.Residual(f_eval)
        search = self.search
        if isinstance(search, CeresTrustRegion):
            y_diff = (state.y_eval**ω - y**ω).ω
            if self.st.linear_solver == "cholesky":
                # the trial was solved exactly with the damping of the current step size
                lam = 1.0 / (self.st.initial_radius * state.search_state[0])
                pred = damped_model_reduction(self.st, state.descent_state, y_diff, lam)
            else:  # inexact PCG step: evaluate the model itself
                pred = model_reduction(self.st, state.descent_state, self.descent.v, y_diff)
            search = eqx.tree_at(lambda s: s.pred, search, pred, is_leaf=lambda x: x is None)
        step_size, accept, search_result, search_state = search.step(
            state.first_step, y, state.y_eval, state.f_info, f_eval_info, state.search_state)
        num_accepted_steps = state.num_accepted_steps + jnp.where(accept, 1, 0)
        num_since = jnp.where(accept, 0, state.num_steps_since_acceptance + 1)

        def accepted(descent_state):
            descent_state = self.descent.query(state.y_eval, f_eval_info, descent_state)
            y_diff = (state.y_eval**ω - y**ω).ω
            f_diff = (f_eval_info.residual**ω - state.f_info.residual**ω).ω
            terminate = cauchy_termination(self.rtol, self.atol, self.norm, state.y_eval,
                                           y_diff, f_eval_info.residual, f_diff)
            return state.y_eval, f_eval_info, aux_eval, descent_state, terminate

        def rejected(descent_state):
            return y, state.f_info, state.aux, descent_state, jnp.array(False)

        y, f_info, aux, descent_state, terminate = filter_cond(
            accept, accepted, rejected, state.descent_state)
        y_descent, descent_result = self.descent.step(step_size, descent_state)
        y_eval = (y**ω + y_descent**ω).ω
        result = optx.RESULTS.where(search_result == optx.RESULTS.successful, descent_result,
                                    search_result)
        prev_aux = tree_where(state.first_step, aux, state.aux)
        new_state = _GaussNewtonState(
            first_step=jnp.array(False), y_eval=y_eval, search_state=search_state,
            f_info=f_info, aux=aux, descent_state=descent_state, terminate=terminate,
            result=result, num_steps=state.num_steps + 1, num_accepted_steps=num_accepted_steps,
            num_steps_since_acceptance=num_since)
        return y, new_state, prev_aux

    def step(self, fn, y, args, options, state, tags):
        st = self.st
        y_new, new_state, aux = self._gauss_newton_step(fn, y, args, state)
        accepted = new_state.num_accepted_steps > state.num_accepted_steps
        cost_old = cost_of(state.f_info.residual)
        cost_new = cost_of(new_state.f_info.residual)
        f_stop = accepted & ~state.first_step & (cost_old - cost_new <= st.ftol * cost_old)
        g_stop = accepted & (new_state.descent_state["gmax"] <= st.gtol)
        x_stop = new_state.terminate
        leaves = jax.tree_util.tree_leaves(new_state.y_eval)
        trial_finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(a)) for a in leaves]))
        if st.method == "gn":
            r_stop = jnp.array(False)
            nonfinite = ~trial_finite | ~jnp.isfinite(cost_new)
        else:
            radius = st.initial_radius * new_state.search_state[0]
            r_stop = radius < MIN_RADIUS
            nonfinite = r_stop & ~trial_finite
            nonfinite = nonfinite | (accepted & ~jnp.isfinite(cost_new))
        reason = new_state.descent_state["reason"]
        for flag, code in ((r_stop, REASON_RADIUS), (x_stop, REASON_XTOL), (g_stop, REASON_GTOL),
                           (f_stop, REASON_FTOL), (nonfinite, REASON_NONFINITE)):
            reason = jnp.where(flag & (reason == REASON_RUNNING), code, reason)
        reason = jnp.where(nonfinite, REASON_NONFINITE, reason)
        terminate = x_stop | f_stop | g_stop | r_stop | nonfinite
        result = optx.RESULTS.where(nonfinite, optx.RESULTS.nonfinite, new_state.result)
        ds = dict(new_state.descent_state)
        ds["reason"] = reason
        new_state = eqx.tree_at(lambda s: (s.terminate, s.result, s.descent_state), new_state,
                                (terminate, result, ds))
        if st.verbose:
            step_norm = jnp.sqrt(sum(jnp.sum((a - b) ** 2) for a, b in zip(
                leaves, jax.tree_util.tree_leaves(y_new))))
            lam = (jnp.zeros(()) if st.method == "gn"
                   else 1.0 / (st.initial_radius * new_state.search_state[0]))
            jax.debug.callback(_print_step, state.num_steps, accepted, cost_new, step_norm, lam,
                               ordered=True)
        return y_new, new_state, aux


def make_solver(st: Static, v):
    if st.method == "gn":
        search = optx.LearningRate(1.0)
    elif st.method == "lm":
        search = CeresTrustRegion()
    else:
        raise ValueError(f"SolveOptions(method={st.method!r}) is not implemented by the Schur "
                         "solver; use 'lm' or 'gn'.")
    return SchurLM(rtol=st.xtol, atol=st.xtol, norm=optx.max_norm,
                   descent=SchurDescent(st=st, v=v), search=search, verbose=_no_verbose, st=st)


def run_solve(st: Static, v):
    """The whole solve for one problem (pure; jit- and vmap-able). Returns a dict."""
    y0 = initial_y(st, v)
    fn = lambda y, a: (residual_fn(st, y, a), None)  # noqa: E731
    cost0 = cost_of(residual_fn(st, y0, v))
    solver = make_solver(st, v)
    # +1: optimistix spends its first step evaluating the start (no trial step)
    sol = optx.least_squares(fn, solver, y0, args=v, max_steps=st.max_steps + 1, has_aux=True,
                             throw=False)
    y = sol.value
    cost1 = cost_of(residual_fn(st, y, v))
    reason = sol.state.descent_state["reason"]
    return dict(y=y, initial_cost=cost0, final_cost=cost1,
                num_steps=sol.stats["num_steps"],
                num_accepted=sol.state.num_accepted_steps,
                result=sol.result._value, reason=reason)
