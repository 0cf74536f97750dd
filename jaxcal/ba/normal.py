"""Residuals, block normal equations and the model's predicted cost change.

`normal_blocks` linearises every term once per accepted step and keeps only what the
reduced-camera-system solvers need (`NormalBlocks`): W = Jc^T Jp per observation, the
per-image camera blocks U_img = sum Jc^T Jc, the point blocks V, the gradients and, per
camera-side prior term, its J^T J blocks. Held unknowns (masks) have zero Jacobian columns.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from . import _kernels as K
from .data import ProblemData, Unknowns, frame
from .plan import CHUNKED_MIN_OBS, Structure
from .terms import TermBlocks, kept_point_cols

MIN_DIAGONAL, MAX_DIAGONAL = 1e-6, 1e32  # Ceres LM diagonal clamp


class CameraBlocks(eqx.Module):
    """One camera-side term's contribution: H = J^T J blocks (n, c, c) at flat columns
    cols (n, c), and its rows' linearisation (for the predicted reduction)."""

    H: Float[Array, "n c c"]
    cols: Int[Array, "n c"]
    jac: Float[Array, "n r c"]
    residual: Float[Array, "n r"]


class NormalBlocks(eqx.Module):
    """Undamped block normal equations at one linearisation point (see module docstring)."""

    W: Float[Array, "n_obs m 3"]
    U_img: Float[Array, "n_view m m"]  # per image (rig problems: per view)
    V: Float[Array, "n_pt 3 3"]  # identity on held / inestimable points
    gc: Float[Array, " n_c"]
    gp: Float[Array, "n_pt 3"]
    diag_c: Float[Array, " n_c"]  # diag(J^T J), camera side
    cmask: Float[Array, " n_c"]  # 1 free, 0 held camera-side column
    active: Bool[Array, " n_pt"]  # free and estimable points
    camera_terms: tuple  # CameraBlocks per camera-side prior term
    gmax: Float[Array, ""]  # |g|_inf

    @property
    def Dc(self):
        return jnp.clip(self.diag_c, MIN_DIAGONAL, MAX_DIAGONAL)

    @property
    def Dp(self):
        return jnp.clip(jnp.einsum("pii->pi", self.V), MIN_DIAGONAL, MAX_DIAGONAL)


def residual_fn(st: Structure, y: Unknowns, data: ProblemData):
    """Residual pytree (reprojection, then each prior term); cost = 0.5 |.|^2. From
    CHUNKED_MIN_OBS observations the reprojection rows are evaluated in chunks (no
    per-observation copies of the camera and point parameters at once)."""
    fr = frame(st, y, data)
    if st.n_obs >= CHUNKED_MIN_OBS:
        rep = _chunked_reprojection_residual(st, fr, data)
    else:
        rep = data.reprojection.residual(st, fr)
    return (rep,) + tuple(t.residual(st, fr) for t in data.priors)


def _obs_chunk(st: Structure, term, k):
    """Chunk k of the observations as a term of the same class (the last one shifted back
    to end at n_obs) and (start, new): new marks observations not in an earlier chunk."""
    chunk = max(1, min(OBS_CHUNK, st.n_obs))
    start = jnp.minimum(k * chunk, st.n_obs - chunk)
    sub = eqx.tree_at(_obs_fields, term, tuple(jax.lax.dynamic_slice_in_dim(a, start, chunk)
                                               for a in _obs_fields(term)))
    return sub, start, start + jnp.arange(chunk) >= k * chunk


def _obs_fields(t):
    base = (t.pixels, t.weight, t.obs_img, t.obs_pt, t.obs_grp, t.obs_cols)
    return base if t.robust is None else base + (t.robust,)


def _num_chunks(st: Structure):
    return -(-st.n_obs // max(1, min(OBS_CHUNK, st.n_obs)))


def _chunked_reprojection_residual(st: Structure, fr, data: ProblemData):
    term = data.reprojection

    def body(out, k):
        sub, start, _ = _obs_chunk(st, term, k)
        return jax.lax.dynamic_update_slice_in_dim(out, sub.residual(st, fr), start, 0), None

    out = jnp.zeros(term.pixels.shape, data.translation.dtype)
    return jax.lax.scan(body, out, jnp.arange(_num_chunks(st)))[0]


def cost_of(r) -> Float[Array, ""]:
    return 0.5 * sum(jnp.sum(a * a) for a in jax.tree_util.tree_leaves(r))


def camera_mask(st: Structure, data: ProblemData, pose_mask) -> Float[Array, " n_c"]:
    parts = [pose_mask.reshape(-1), data.intr_mask.reshape(-1)]
    if st.kept_points:
        kept = jnp.asarray(st.kept_points, jnp.int32)
        parts.append(jnp.repeat(data.point_mask[kept], 3))
    return jnp.concatenate(parts)


def kept_mask(st: Structure) -> Bool[Array, " n_pt"]:
    """(n_pt,) True for the points kept on the camera side (`Structure.kept_points`)."""
    m = jnp.zeros(st.n_pt, bool)
    return m.at[jnp.asarray(st.kept_points, jnp.int32)].set(True) if st.kept_points else m


def _route_kept(st: Structure, b: TermBlocks, is_kept) -> TermBlocks:
    """A point-side term's rows on kept points as camera-side rows (their point Jacobian at
    the point's camera-side columns); rows on eliminated points unchanged."""
    if not st.kept_points or b.pt_jac is None:
        return b
    krow = is_kept[b.pt_idx].astype(b.pt_jac.dtype)[:, None, None]
    cam = [b.pt_jac * krow]
    cols = [kept_point_cols(st, b.pt_idx)]
    if b.cam_jac is not None:
        cam, cols = [b.cam_jac] + cam, [b.cam_cols] + cols
    return TermBlocks(residual=b.residual, cam_jac=jnp.concatenate(cam, axis=2),
                      cam_cols=jnp.concatenate(cols, axis=1), pt_jac=b.pt_jac * (1.0 - krow),
                      pt_idx=b.pt_idx, pt_support=b.pt_support)


def _kept_reprojection(st: Structure, rep: TermBlocks, data: ProblemData, cmask_ext):
    """The reprojection rows of kept points as one camera-side block: their camera columns
    and the point's, [Jc | Jp] (the main assembly leaves these rows out)."""
    ko = data.index.kept_obs
    pt = data.index.obs_pt[ko]
    b = TermBlocks(residual=rep.residual[ko],
                   cam_jac=jnp.concatenate([rep.cam_jac[ko], rep.pt_jac[ko]], axis=2),
                   cam_cols=jnp.concatenate([data.index.obs_cols[ko], kept_point_cols(st, pt)],
                                            axis=1))
    return _camera_blocks(b, cmask_ext)


def to_flat(st: Structure, data: ProblemData, per_obs):
    """Sum per-observation camera-side rows (N, m) into the flat camera vector (n_c,):
    first per image (row segment sum, fast), then a small scatter through img_cols."""
    per_img = jax.ops.segment_sum(per_obs, data.index.obs_img, num_segments=st.views)
    return K.segsum(per_img.reshape(-1), data.index.img_cols.reshape(-1), st.n_c)


OBS_CHUNK = 8192  # observations per step of the chunked reprojection linearisation


def _reprojection_blocks(st: Structure, fr, data: ProblemData, cmask_ext, W0=None):
    """The reprojection term's blocks in one chunked pass over the observations (lax.scan):
    per chunk its Jacobian, then W = Jc^T Jp (written into place), the per-image
    [Jc^T Jc | Jc^T e], the point blocks V = Jp^T Jp, gp = Jp^T e and the ray support, so no
    (n_obs, ...) Jacobian array is ever materialised (on large problems those arrays would
    be most of the solve's temporaries). Returns W (unmasked by point activity), U_aug (n_img, m,
    m + 1), V (n_pt, 3, 3), gp (n_pt, 3), cnt (n_pt,). The last chunk is shifted back to
    end at n_obs; its observations already counted go to the dump segments. W0: an
    (n_obs, m, 3) buffer to write W into (its values are all overwritten: the previous
    step's W, so XLA can update it in place instead of holding two)."""
    term = data.reprojection
    n_obs, n_img, n_pt, m = st.n_obs, st.views, st.n_pt, st.m
    dtype = data.translation.dtype

    def body(carry, k):
        W, U_aug, V, gp, cnt = carry
        sub, start, new = _obs_chunk(st, term, k)
        tb = sub.linearize(st, fr)
        e = tb.residual
        Jc = tb.cam_jac * cmask_ext[tb.cam_cols][:, None, :]
        Jp = tb.pt_jac
        W = jax.lax.dynamic_update_slice_in_dim(W, K.btb(Jc, Jp), start, 0)
        J = jnp.concatenate([Jc, e[:, :, None]], axis=2)  # (chunk, 2, m + 1)
        gram = Jc[:, 0, :, None] * J[:, 0, None, :] + Jc[:, 1, :, None] * J[:, 1, None, :]
        img = jnp.where(new, sub.obs_img, n_img)
        pt = jnp.where(new, tb.pt_idx, n_pt)
        U_aug = U_aug.at[img].add(gram)
        V = V.at[pt].add(K.btb(Jp, Jp))
        gp = gp.at[pt].add(K.btv_reduce(Jp, e))
        cnt = cnt.at[pt].add(tb.pt_support)
        return (W, U_aug, V, gp, cnt), None

    init = (jnp.zeros((n_obs, m, 3), dtype) if W0 is None else W0,
            jnp.zeros((n_img + 1, m, m + 1), dtype),
            jnp.zeros((n_pt + 1, 3, 3), dtype), jnp.zeros((n_pt + 1, 3), dtype),
            jnp.zeros(n_pt + 1, dtype))
    if n_obs == 0:
        W, U_aug, V, gp, cnt = init
    else:
        (W, U_aug, V, gp, cnt), _ = jax.lax.scan(body, init, jnp.arange(_num_chunks(st)))
    return W, U_aug[:-1], V[:-1], gp[:-1], cnt[:-1]


def _camera_blocks(b: TermBlocks, cmask_ext) -> CameraBlocks:
    """A camera-side term's blocks with held columns zeroed (cmask_ext: (n_c + 1,) mask)."""
    Jt = b.cam_jac * cmask_ext[b.cam_cols][:, None, :]
    return CameraBlocks(H=jnp.einsum("nri,nrj->nij", Jt, Jt), cols=b.cam_cols, jac=Jt,
                        residual=b.residual)


def prior_linearizations(st: Structure, fr, data: ProblemData) -> tuple:
    """The prior terms' TermBlocks at frame fr. A term that couples a point to camera-side
    unknowns declares it (`terms.keeps_points`): the plan keeps that point on the camera
    side and the term's linearisation gives camera-side columns only. A linearisation that
    still gives both point and camera-side Jacobians is refused (at trace time, before any
    step) rather than its cross block silently dropped."""
    blocks = tuple(t.linearize(st, fr) for t in data.priors)
    for t, b in zip(data.priors, blocks):
        if b.cam_jac is not None and b.pt_jac is not None:
            raise ValueError(f"{type(t).__name__}.linearize gives rows over camera-side and point "
                             "unknowns, whose cross blocks only the reprojection term's "
                             "elimination assembles: declare the rows' blocks() (the plan then "
                             "keeps the points on the camera side; see jaxcal.ba.terms) and "
                             "return their point columns via kept_point_cols.")
    return blocks


def term_linearizations(st: Structure, y: Unknowns, data: ProblemData):
    """Every term's rows linearised at y, before any assembly: (the reprojection term's
    TermBlocks, or None where `normal_blocks` linearises it in chunks, and a tuple of the
    prior terms' TermBlocks). `ba.execution.stepped` runs this as its own executable."""
    fr = frame(st, y, data)
    rep = None if st.n_obs >= CHUNKED_MIN_OBS else data.reprojection.linearize(st, fr)
    return rep, prior_linearizations(st, fr, data)


def normal_blocks(st: Structure, y: Unknowns, data: ProblemData, pose_mask,
                  previous: NormalBlocks | None = None, linearized=None) -> NormalBlocks:
    """The block normal equations at y with the camera mask of `pose_mask` (the solve's or
    the covariance's). previous: blocks of the same structure that are no longer needed
    (the last accepted step's): large problems build W in their buffer. linearized:
    `term_linearizations(st, y, data)` where the caller has it."""
    dtype = data.translation.dtype
    n_c, n_pt = st.n_c, st.n_pt
    cmask = camera_mask(st, data, pose_mask)
    cmask_ext = K.ext(cmask)
    pmask = data.point_mask
    idx = data.index
    rep, priors = term_linearizations(st, y, data) if linearized is None else linearized
    is_kept = kept_mask(st)
    priors = tuple(_route_kept(st, b, is_kept) for b in priors)
    chunked = st.n_obs >= CHUNKED_MIN_OBS
    if chunked:
        W, U_aug, V, gp, cnt = _reprojection_blocks(
            st, frame(st, y, data), data, cmask_ext, None if previous is None else previous.W)
    else:
        cnt = K.segsum(rep.pt_support, idx.obs_pt, n_pt)

    # points seen by fewer than two weighted rays (and no 3-D prior) are held: not estimable
    for b in priors:
        if b.pt_jac is not None:
            cnt = cnt + K.segsum(b.pt_support, b.pt_idx, n_pt)
    active = (cnt >= 2) & (pmask > 0) & ~is_kept  # kept points: camera-side unknowns
    act = active.astype(dtype)

    if chunked:
        W = W * act[idx.obs_pt][:, None, None]  # held points: no coupling (V, gp: set below)
        U_img = U_aug[:, :, :-1]
        ic = idx.img_cols.reshape(-1)
        gc = K.segsum(U_aug[:, :, -1].reshape(-1), ic, n_c)
        diag_c = K.segsum(jnp.einsum("nii->ni", U_img).reshape(-1), ic, n_c)
    else:
        e = rep.residual
        Jc = rep.cam_jac * cmask_ext[idx.obs_cols][:, None, :]
        if st.kept_points:  # kept points' rows enter whole as a camera-side block instead
            Jc = Jc * (1.0 - is_kept[idx.obs_pt].astype(dtype))[:, None, None]
        Jp = rep.pt_jac * act[idx.obs_pt][:, None, None]
        gc = to_flat(st, data, K.btv_reduce(Jc, e))
        diag_c = to_flat(st, data, jnp.sum(Jc * Jc, axis=1))
        gp = K.segsum(K.btv_reduce(Jp, e), idx.obs_pt, n_pt)
        V = K.segsum(K.btb(Jp, Jp), idx.obs_pt, n_pt)

        def gram(i):
            J = Jc[i]
            return J[:, 0, :, None] * J[:, 0, None, :] + J[:, 1, :, None] * J[:, 1, None, :]

        U_img = K.scan_segment_sum(gram, (jnp.arange(st.n_obs),), idx.obs_img, st.views)
        W = K.btb(Jc, Jp)

    camera_terms = []
    for b in priors:
        if b.pt_jac is not None:
            Jt = b.pt_jac * act[b.pt_idx][:, None, None]
            V = V + K.segsum(jnp.einsum("nri,nrj->nij", Jt, Jt), b.pt_idx, n_pt)
            gp = gp + K.segsum(jnp.einsum("nri,nr->ni", Jt, b.residual), b.pt_idx, n_pt)
        if b.cam_jac is not None:
            cb = _camera_blocks(b, cmask_ext)
            gc = gc + K.segsum(jnp.einsum("nri,nr->ni", cb.jac, b.residual).reshape(-1),
                               b.cam_cols.reshape(-1), n_c)
            diag_c = diag_c + K.segsum(jnp.einsum("nii->ni", cb.H).reshape(-1),
                                       b.cam_cols.reshape(-1), n_c)
            camera_terms.append(cb)
    if st.kept_points:
        cb = _kept_reprojection(st, rep, data, cmask_ext)
        gc = gc + K.segsum(jnp.einsum("nri,nr->ni", cb.jac, cb.residual).reshape(-1),
                           cb.cols.reshape(-1), n_c)
        diag_c = diag_c + K.segsum(jnp.einsum("nii->ni", cb.H).reshape(-1),
                                   cb.cols.reshape(-1), n_c)
        camera_terms.append(cb)
    V = jnp.where(active[:, None, None], V, jnp.eye(3, dtype=dtype))
    gp = jnp.where(active[:, None], gp, 0.0)
    gmax = jnp.max(jnp.abs(gc)) if n_c else jnp.zeros((), dtype)
    if n_pt:
        gmax = jnp.maximum(gmax, jnp.max(jnp.abs(gp)))
    return NormalBlocks(W=W, U_img=U_img, V=V, gc=gc, gp=gp, diag_c=diag_c, cmask=cmask,
                        active=active, camera_terms=tuple(camera_terms), gmax=gmax)


def normal_blocks_struct(st: Structure, y: Unknowns, data: ProblemData,
                         pose_mask) -> NormalBlocks:
    """The shapes and dtypes (jax.ShapeDtypeStruct leaves) of `normal_blocks(st, y, data,
    pose_mask)`, for the LM state's initial blocks, without tracing the reprojection term's
    Jacobian: jax.eval_shape of `normal_blocks` itself is a sizeable part of the solve's
    trace, which every process pays, also when the compile comes from the persistent cache.
    Only the camera-side prior terms are traced, through the same `prior_linearizations` and
    `_camera_blocks` as normal_blocks; tests compare it with
    eqx.filter_eval_shape(normal_blocks)."""
    dtype = data.translation.dtype
    m = data.index.obs_cols.shape[1]

    def camera_terms():
        out = ()
        if data.priors:
            fr, cmask_ext = frame(st, y, data), K.ext(camera_mask(st, data, pose_mask))
            is_kept = kept_mask(st)
            blocks = (_route_kept(st, b, is_kept) for b in prior_linearizations(st, fr, data))
            out = tuple(_camera_blocks(b, cmask_ext) for b in blocks if b.cam_jac is not None)
        if st.kept_points:  # `_kept_reprojection`'s block
            n, c = data.index.kept_obs.shape[0], m + 3
            out += (CameraBlocks(H=jnp.zeros((n, c, c), dtype), cols=jnp.zeros((n, c), jnp.int32),
                                 jac=jnp.zeros((n, 2, c), dtype),
                                 residual=jnp.zeros((n, 2), dtype)),)
        return out

    def f(*shape, dt=dtype):
        return jax.ShapeDtypeStruct(shape, dt)

    cmask = eqx.filter_eval_shape(camera_mask, st, data, pose_mask)
    return NormalBlocks(W=f(st.n_obs, m, 3), U_img=f(st.views, m, m), V=f(st.n_pt, 3, 3),
                        gc=f(st.n_c), gp=f(st.n_pt, 3), diag_c=f(st.n_c), cmask=cmask,
                        active=f(st.n_pt, dt=jnp.bool_),
                        camera_terms=eqx.filter_eval_shape(camera_terms), gmax=f())


def flat_camera_step(st: Structure, d: Unknowns):
    """The camera-side part of a step as the flat (n_c,) vector."""
    parts = [jnp.concatenate([d.rot, d.trans], 1).reshape(-1)]
    if d.intr is not None:
        parts.append(d.intr.reshape(-1))
    if st.kept_points:
        parts.append(d.pts[jnp.asarray(st.kept_points, jnp.int32)].reshape(-1))
    return jnp.concatenate(parts)


def split_step(st: Structure, dc, dp) -> Unknowns:
    """Flat camera step + point step -> Unknowns-shaped step."""
    pose = dc[: 6 * st.n_img].reshape(st.n_img, 6)
    intr = dc[6 * st.n_img:st.kept_col0].reshape(st.n_cam, st.k) if st.k else None
    if st.kept_points:  # their step is camera-side; the elimination left them at zero
        dp = dp.at[jnp.asarray(st.kept_points, jnp.int32)].set(
            dc[st.kept_col0:].reshape(-1, 3))
    return Unknowns(rot=pose[:, :3], trans=pose[:, 3:], intr=intr, pts=dp)


def model_reduction(st: Structure, blocks: NormalBlocks, data: ProblemData, d: Unknowns):
    """Predicted cost change g^T d + d^T H d / 2 of step d under the (undamped) block normal
    equations it was solved on (corrected robust residuals, priors included). Equals
    0.5 (|r + J d|^2 - |r|^2), Ceres's model cost change, without a Jacobian product."""
    idx = data.index
    dc = flat_camera_step(st, d) * blocks.cmask
    dc_ext = K.ext(dc)
    dci = dc_ext[idx.img_cols]  # (n_img, m)
    quad = jnp.sum(dci * jnp.einsum("nij,nj->ni", blocks.U_img, dci))
    for cb in blocks.camera_terms:
        x = dc_ext[cb.cols]
        quad = quad + jnp.sum(x * jnp.einsum("nij,nj->ni", cb.H, x))
    pred = blocks.gc @ dc + 0.5 * quad
    dp = jnp.where(blocks.active[:, None], d.pts, 0.0)
    quad = jnp.sum(dp * jnp.einsum("pij,pj->pi", blocks.V, dp))
    cross = jnp.sum(dc_ext[idx.obs_cols] * K.bmv(blocks.W, dp[idx.obs_pt]))
    quad = quad + 2.0 * cross
    return pred + jnp.sum(blocks.gp * dp) + 0.5 * quad


def damped_model_reduction(st: Structure, blocks: NormalBlocks, d: Unknowns, lam):
    """`model_reduction` of a step that solves the damped system (H + lam D) d = -g exactly
    (the Cholesky solvers): then d^T H d = -g^T d - lam d^T D d, so the predicted change is
    (g^T d - lam d^T D d) / 2, from the step alone (O(unknowns), not O(observations))."""
    dc = flat_camera_step(st, d) * blocks.cmask
    pred = 0.5 * (blocks.gc @ dc - lam * jnp.sum(blocks.Dc * dc * dc))
    dp = jnp.where(blocks.active[:, None], d.pts, 0.0)
    return pred + 0.5 * (jnp.sum(blocks.gp * dp) - lam * jnp.sum(blocks.Dp * dp * dp))
