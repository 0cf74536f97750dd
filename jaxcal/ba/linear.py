"""The reduced camera system S dc = b and its lineax solvers.

After the 3x3 point blocks are eliminated, the damped normal equations leave
S = U + lam D_c - W V^-1 W^T (+ camera-side prior blocks, + 1 on held columns), n_c x n_c.
`ReducedCameraSystem` is that S as a `lineax.AbstractLinearOperator` (symmetric positive
definite): `mv` is the implicit product (two gathers and segment sums over observations, S is
never formed), `as_matrix` the dense assembly, `band_blocks` its block-tridiagonal storage and
`block_jacobi` the Schur-Jacobi preconditioner blocks. Three solvers take it:

* `lx.Cholesky()`: dense (lineax's own; Ceres DENSE_SCHUR), up to a few thousand unknowns;
* `BandedCholesky`: block-tridiagonal Cholesky in reverse Cuthill-McKee order, for sequential
  blocks whose camera graph is banded (n bs^2 instead of n^3 / 3);
* `SchurJacobiPCG`: preconditioned CG with Ceres's Nash-Sofer forcing (ITERATIVE_SCHUR +
  SCHUR_JACOBI), O(observations) memory.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
from jaxtyping import Array, Float

from . import _kernels as K
from .data import ProblemData
from .normal import NormalBlocks, to_flat
from .plan import PAIR_CHUNK, Structure

PCG_DEBUG = False


class ReducedCameraSystem(lx.AbstractLinearOperator):
    """S = U + lam D_c - W V_lam^-1 W^T + priors + (1 - cmask) I (see module docstring)."""

    blocks: NormalBlocks
    Vinv: Float[Array, "n_pt 3 3"]  # (V + lam D_p)^-1
    lam: Float[Array, ""]
    data: ProblemData
    st: Structure = eqx.field(static=True)

    @property
    def diag_extra(self):
        return self.lam * self.blocks.Dc + (1.0 - self.blocks.cmask)

    def mv(self, x):
        st, b, idx = self.st, self.blocks, self.data.index
        xe = K.ext(x)
        xi = xe[idx.img_cols]  # (n_img, m)
        out = K.segsum(jnp.einsum("nij,nj->ni", b.U_img, xi).reshape(-1),
                       idx.img_cols.reshape(-1), st.n_c)
        z = K.segsum(K.btv(b.W, xe[idx.obs_cols]), idx.obs_pt, st.n_pt)
        qz = jnp.einsum("pij,pj->pi", self.Vinv, z)
        out = out - to_flat(st, self.data, K.bmv(b.W, qz[idx.obs_pt]))
        out = out + self.diag_extra * x
        for cb in b.camera_terms:
            hx = jnp.einsum("nij,nj->ni", cb.H, xe[cb.cols])
            out = out + K.segsum(hx.reshape(-1), cb.cols.reshape(-1), st.n_c)
        return out

    def _entries(self, mirrored=True):
        """Every contribution to S (see `_image_entries`) plus the camera-side term blocks."""
        return self._image_entries(mirrored) + self._term_entries()

    def _block_fns(self):
        """(pair_block(a, c), self_block(i)): the track pair's block Z_a W_c^T and the
        observation's Z_i W_i^T (m, m) for index arrays of a scan chunk, Z = W V^-1."""
        b, idx = self.blocks, self.data.index
        # Z is formed per scan chunk, never for all observations at once (an (n_obs, m, 3)
        # array would be the solve's largest temporary beside W on a large block); the same
        # products in the same order, so the result equals the whole-array Z bitwise

        def pair_block(a, c):  # the pair's point is a's (gathered here, not stored per pair)
            return K.outer_sum3(K.bmm(b.W[a], self.Vinv[idx.obs_pt[a]]), b.W[c])

        def self_block(i):
            return K.outer_sum3(K.bmm(b.W[i], self.Vinv[idx.obs_pt[i]]), b.W[i])

        return pair_block, self_block

    def _self_entries(self, self_block):
        """Per image: U - sum_a Z_a W_a^T (each observation with itself, no pair gathers)."""
        st, idx = self.st, self.data.index
        D_img = self.blocks.U_img - K.scan_segment_sum(self_block, (jnp.arange(st.n_obs),),
                                                       idx.obs_img, st.views)
        return [(D_img, idx.img_cols, idx.img_cols)]

    def _image_entries(self, mirrored=True):
        """S as (values (n, a, a), rows (n, a), cols (n, a)) block lists: per image its own
        blocks, per image pair the coupling (camera-pair-level assembly: per track pair the
        block Z_a W_b^T, Z = W V^-1, summed per image pair by a sorted segment sum); the
        damped diagonal is added by the callers. mirrored: the
        image-pair couplings also at their transposed position (a full S); else once, with
        a same-image pair's block (which holds both orders) as its lower triangle."""
        st, idx = self.st, self.data.index
        pair_block, self_block = self._block_fns()
        out = self._self_entries(self_block)
        ic = idx.img_cols
        if st.n_ip:
            Bip = K.scan_segment_sum(pair_block, (idx.pair_a, idx.pair_b),
                                     idx.pair_ip, st.n_ip, chunk=PAIR_CHUNK, sorted_=True)
            ca, cb_ = ic[idx.ip_a], ic[idx.ip_b]
            off = (idx.ip_a != idx.ip_b)[:, None, None]  # same-image pairs hold both orders
            if mirrored:
                out += _mirrored(Bip, ca, cb_, off)
            else:
                # once: a different-image block's entries that land on S's diagonal (shared
                # intrinsic columns) count twice, as block + transpose do in the full S
                lower = jnp.tril(jnp.ones((st.m, st.m), bool))
                diag = ca[:, :, None] == cb_[:, None, :]
                once = jnp.where(off, jnp.where(diag, 2.0 * Bip, Bip),
                                 jnp.where(lower, Bip, 0.0))
                out.append((-once, ca, cb_))
        return out

    def _term_entries(self):
        """The camera-side term blocks (their columns are arbitrary) as entries of S."""
        return [(t.H, t.cols, t.cols) for t in self.blocks.camera_terms]

    def as_matrix(self):
        """The dense S (n_c, n_c). The per-image and image-pair blocks are summed as whole
        sub-blocks (6 x 6 pose-pose, 6 x k pose-intrinsic, k x k intrinsic-intrinsic) into
        block-indexed tensors, one windowed scatter per sub-block instead of one scalar
        scatter per entry; the intrinsic-pose part is the pose-intrinsic part transposed (the
        entries hold both orientations of every coupling). The camera-side term blocks,
        whose columns are arbitrary, are scattered entry by entry."""
        st, idx = self.st, self.data.index
        nb, ng, k = st.n_img, st.n_cam, st.k
        dtype = self.lam.dtype
        terms = self._term_entries()
        # block-indexed tensors with a dump block row/column (index nb / ng) each
        acc = (jnp.zeros((nb + 1, nb + 1, 6, 6), dtype), jnp.zeros((nb + 1, ng + 1, 6, k), dtype),
               jnp.zeros((ng + 1, ng + 1, k, k), dtype))
        if direct_pairs(st):
            # the track pairs' blocks go straight into S's block tensors, chunk by chunk: the
            # image pairs' accumulator (n_ip, m, m) would be larger than S itself (many view
            # pairs, as in a rig, each holding a whole m x m block)
            pair_block, self_block = self._block_fns()
            for vals, rows, cols in self._self_entries(self_block):
                acc = _add_blocks(st, acc, vals, rows, cols)
            ic = jnp.concatenate([idx.img_cols, _dump_columns(st)[None]])  # + a dump view
            dump = jnp.full((1,), st.views, idx.ip_a.dtype)  # the dump image pair's views
            ia, ib = (jnp.concatenate([v, dump]) for v in (idx.ip_a, idx.ip_b))
            chunk = DIRECT_PAIR_CHUNK
            n = idx.pair_a.shape[0]
            pad = (-n) % chunk

            def chunks(x, fill):
                return jnp.pad(x, (0, pad), constant_values=fill).reshape(-1, chunk)

            xs = (chunks(idx.pair_a, 0), chunks(idx.pair_b, 0), chunks(idx.pair_ip, st.n_ip))

            def body(acc, x):
                a, c, seg = x
                va, vb_ = ia[seg], ib[seg]
                off = (va != vb_)[:, None, None]
                for vals, rows, cols in _mirrored(pair_block(a, c), ic[va], ic[vb_], off):
                    acc = _add_blocks(st, acc, vals, rows, cols)
                return acc, None

            acc, _ = jax.lax.scan(body, acc, xs)
        else:
            for vals, rows, cols in self._image_entries():
                acc = _add_blocks(st, acc, vals, rows, cols)
        PP, PI, II = acc[0][:nb, :nb], acc[1][:nb, :ng], acc[2][:ng, :ng]
        top = jnp.concatenate([PP.transpose(0, 2, 1, 3).reshape(6 * nb, 6 * nb),
                               PI.transpose(0, 2, 1, 3).reshape(6 * nb, ng * k)], axis=1)
        PIt = jnp.swapaxes(PI, 2, 3).transpose(1, 2, 0, 3).reshape(ng * k, 6 * nb)
        bottom = jnp.concatenate([PIt, II.transpose(0, 2, 1, 3).reshape(ng * k, ng * k)], axis=1)
        S = jnp.concatenate([top, bottom], axis=0)
        if st.kept_points:  # their columns are reached by the camera-side term blocks only
            pad = st.n_c - st.kept_col0
            S = jnp.pad(S, ((0, pad), (0, pad)))
        if terms:
            n = st.n_c + 1
            flat = jnp.zeros(n * n, dtype)
            for vals, rows, cols in terms:
                idx = (rows[:, :, None] * n + cols[:, None, :]).reshape(-1)
                flat = flat + jax.ops.segment_sum(vals.reshape(-1), idx, num_segments=n * n)
            S = S + flat.reshape(n, n)[:-1, :-1]
        return S + jnp.diag(self.diag_extra)

    def _as_matrix_scalar(self):
        """S by one scalar scatter per entry (the reference `as_matrix` is tested against)."""
        n = self.st.n_c + 1
        S = jnp.zeros(n * n, self.lam.dtype)
        for vals, rows, cols in self._entries():
            idx = (rows[:, :, None] * n + cols[:, None, :]).reshape(-1)
            S = S + jax.ops.segment_sum(vals.reshape(-1), idx, num_segments=n * n)
        S = S.reshape(n, n)[:-1, :-1]
        return S + jnp.diag(self.diag_extra)

    def coo(self):
        """S as COO triplets (rows, cols, vals), flat int32 / float arrays of a static length,
        each contribution once in one orientation (the lower triangle of every symmetric
        block, the image-pair couplings once): a sparse factorisation sums duplicates and
        reads (r, c) and (c, r) as the same entry. Entries of the dump column n_c carry value
        0 and index 0; the damped diagonal is included."""
        n = self.st.n_c
        r, c, x = [], [], []
        for vals, rows, cols in self._entries(mirrored=False):
            a = vals.shape[1]
            if vals.shape[2] == a and rows is cols:  # a symmetric block: its lower triangle
                ti, tj = np.tril_indices(a)
                r.append(rows[:, ti].reshape(-1))
                c.append(cols[:, tj].reshape(-1))
                x.append(vals[:, ti, tj].reshape(-1))
            else:
                r.append(jnp.broadcast_to(rows[:, :, None], vals.shape).reshape(-1))
                c.append(jnp.broadcast_to(cols[:, None, :], vals.shape).reshape(-1))
                x.append(vals.reshape(-1))
        r.append(jnp.arange(n, dtype=jnp.int32))
        c.append(jnp.arange(n, dtype=jnp.int32))
        x.append(self.diag_extra)
        r = jnp.concatenate([a.astype(jnp.int32) for a in r])
        c = jnp.concatenate([a.astype(jnp.int32) for a in c])
        x = jnp.concatenate(x)
        ok = (r < n) & (c < n)
        return jnp.where(ok, r, 0), jnp.where(ok, c, 0), jnp.where(ok, x, 0.0)

    def band_blocks(self):
        """S's blocks in block-tridiagonal storage in the order perm = index.band_perm:
        D (nb, bs, bs) diagonal blocks (padding: identity), B (nb, bs, bs) with B[k] =
        S_{k+1,k} (B[nb-1] = 0). Entries above the block diagonal are dropped (symmetric)."""
        st = self.st
        bs, n = st.band, st.n_c
        nb = -(-n // bs)
        dtype = self.lam.dtype
        perm = self.data.index.band_perm
        inv = jnp.full(n + 1, -1, jnp.int32).at[perm].set(jnp.arange(n, dtype=jnp.int32))
        r, c, x = [], [], []
        for vals, rows, cols in self._entries():
            r.append(jnp.broadcast_to(rows[:, :, None], vals.shape).reshape(-1))
            c.append(jnp.broadcast_to(cols[:, None, :], vals.shape).reshape(-1))
            x.append(vals.reshape(-1))
        r.append(jnp.arange(n))
        c.append(jnp.arange(n))
        x.append(self.diag_extra)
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

    def block_jacobi(self):
        """Schur-Jacobi preconditioner: the inverse diagonal blocks of S (per image its 6x6
        pose block, per group its k x k block; merged into one (6 + k) block per image when
        every group has one image), as a `BlockJacobi` (r -> M^-1 r)."""
        st, b, idx = self.st, self.blocks, self.data.index
        n_img, n_cam, k = st.n_img, st.n_cam, st.k
        Z = jnp.einsum("nik,nkl->nil", b.W, self.Vinv[idx.obs_pt])

        def self_block(i):
            return K.outer_sum3(Z[i], b.W[i])

        Q_img = b.U_img - K.scan_segment_sum(self_block, (jnp.arange(st.n_obs),), idx.obs_img,
                                             n_img)
        de = self.diag_extra
        Pp = Q_img[:, :6, :6] + jax.vmap(jnp.diag)(de[: 6 * n_img].reshape(n_img, 6))
        Pi = K.segsum(Q_img[:, 6:, 6:], idx.img_grp, n_cam)
        Pi = Pi + jax.vmap(jnp.diag)(de[6 * n_img:].reshape(n_cam, k))
        Pc = Q_img[:, :6, 6:]
        Pp, Pi, Pc = _add_term_diagonal_blocks(st, b.camera_terms, idx, Pp, Pi, Pc)
        if st.merged_blocks:
            M = jnp.concatenate([jnp.concatenate([Pp, Pc], 2),
                                 jnp.concatenate([jnp.swapaxes(Pc, 1, 2), Pi[idx.img_grp]], 2)], 1)
            return BlockJacobi(pose=None, intr=None, merged=jnp.linalg.inv(M), img_grp=idx.img_grp,
                               st=st)
        return BlockJacobi(pose=jnp.linalg.inv(Pp), intr=jnp.linalg.inv(Pi) if k else Pi,
                           merged=None, img_grp=idx.img_grp, st=st)

    def transpose(self):
        return self

    def in_structure(self):
        return jax.ShapeDtypeStruct((self.st.n_c,), self.lam.dtype)

    def out_structure(self):
        return self.in_structure()


# track pairs per scan step of the direct assembly (`direct_pairs`): each step scatters 6
# (one pose block per view) to 16 (rig views) sets of sub-blocks, so fewer, larger steps
DIRECT_PAIR_CHUNK = 2048


def direct_pairs(st: Structure) -> bool:
    """Whether the dense S is assembled from the track pairs directly (no per-image-pair
    accumulator): where that accumulator, n_ip m^2 values, would outgrow S's n_c^2 (rigs,
    whose many view pairs share few pose blocks; wide unordered collections)."""
    return st.n_ip * st.m * st.m > st.n_c * st.n_c


def _mirrored(B, ca, cb, off):
    """The image-pair blocks B (n, m, m) at (ca, cb) and, where off (different images),
    transposed at (cb, ca), negated: their entries of the full S."""
    return [(-B, ca, cb), (-jnp.where(off, jnp.swapaxes(B, 1, 2), 0.0), cb, ca)]


def _dump_columns(st: Structure):
    """Columns (m,) whose pose / intrinsic blocks are the dump blocks nb / ng of as_matrix's
    block tensors."""
    k = st.k
    return jnp.concatenate([jnp.full(6 * st.view_blocks, 6 * st.n_img, jnp.int32),
                            jnp.full(k, st.kept_col0, jnp.int32)])


def _add_blocks(st: Structure, acc, vals, rows, cols):
    """vals (n, m, m) at columns rows / cols (n, m) added to as_matrix's block tensors
    acc = (PP, PI, II) by whole sub-blocks (6 x 6 pose-pose, 6 x k pose-intrinsic, k x k
    intrinsic-intrinsic); the intrinsic-pose parts are skipped, as S is symmetric and the
    entries hold both orientations of every coupling."""
    PP, PI, II = acc
    nb, k, vb = st.n_img, st.k, st.view_blocks
    # segments of an image's m columns: its pose blocks (6 each), then its group (k)
    segs = [(6 * j, 6, "p") for j in range(vb)] + ([(6 * vb, k, "i")] if k else [])

    def block_of(c, kind):  # columns are >= 0: lax.div (truncation) is floor division
        d = 6 if kind == "p" else k
        return jax.lax.div(c if kind == "p" else c - 6 * nb, jnp.asarray(d, c.dtype))

    for r0, rw, rk in segs:
        bi = block_of(rows[:, r0], rk)
        for c0, cw, ck in segs:
            bj = block_of(cols[:, c0], ck)
            sub = vals[:, r0:r0 + rw, c0:c0 + cw]
            if rk == "p" and ck == "p":
                PP = PP.at[bi, bj].add(sub)
            elif rk == "p":
                PI = PI.at[bi, bj].add(sub)
            elif ck != "p":
                II = II.at[bi, bj].add(sub)
    return PP, PI, II


class BlockJacobi(eqx.Module):
    """Inverse diagonal blocks of S: per image (6, 6) and per group (k, k), or merged
    per image (6 + k, 6 + k) when every group has exactly one image."""

    pose: Float[Array, "n_img 6 6"] | None
    intr: Float[Array, "n_cam k k"] | None
    merged: Float[Array, "n_img m m"] | None
    img_grp: Array
    st: Structure = eqx.field(static=True)

    def __call__(self, r):
        n_img, n_cam, k = self.st.n_img, self.st.n_cam, self.st.k
        rp = r[: 6 * n_img].reshape(n_img, 6)
        ri = r[6 * n_img:].reshape(n_cam, k)
        if self.merged is not None:
            gs = self.img_grp
            z = jnp.einsum("nij,nj->ni", self.merged, jnp.concatenate([rp, ri[gs]], 1))
            zi = jnp.zeros((n_cam, k), r.dtype).at[gs].set(z[:, 6:])
            return jnp.concatenate([z[:, :6].reshape(-1), zi.reshape(-1)])
        zp = jnp.einsum("nij,nj->ni", self.pose, rp).reshape(-1)
        zi = jnp.einsum("gij,gj->gi", self.intr, ri).reshape(-1)
        return jnp.concatenate([zp, zi])


def _add_term_diagonal_blocks(st, camera_terms, idx, Pp, Pi, Pc):
    """Add the parts of camera-side term blocks that fall inside the preconditioner's
    diagonal blocks: pose-pose of one image, intrinsic-intrinsic of one group, and (merged)
    pose-intrinsic of an image and its own group."""
    n6 = 6 * st.n_img
    k = st.k
    for t in camera_terms:
        n, c = t.cols.shape
        ra = jnp.broadcast_to(t.cols[:, :, None], (n, c, c)).reshape(-1)
        ca = jnp.broadcast_to(t.cols[:, None, :], (n, c, c)).reshape(-1)
        v = t.H.reshape(-1)
        valid = (ra < st.n_c) & (ca < st.n_c)
        pose_r, pose_c = ra < n6, ca < n6
        same_pose = valid & pose_r & pose_c & (ra // 6 == ca // 6)
        slot = jnp.where(same_pose, (ra // 6) * 36 + (ra % 6) * 6 + ca % 6, st.n_img * 36)
        Pp = Pp + K.segsum(v, slot, st.n_img * 36).reshape(st.n_img, 6, 6)
        if k:
            gr, gc = (ra - n6) // k, (ca - n6) // k
            same_grp = valid & ~pose_r & ~pose_c & (gr == gc)
            slot = jnp.where(same_grp, gr * k * k + ((ra - n6) % k) * k + (ca - n6) % k,
                             st.n_cam * k * k)
            Pi = Pi + K.segsum(v, slot, st.n_cam * k * k).reshape(st.n_cam, k, k)
            if st.merged_blocks:
                img = ra // 6
                own = valid & pose_r & ~pose_c & (idx.img_grp[jnp.minimum(img, st.n_img - 1)] == gc)
                slot = jnp.where(own, img * 6 * k + (ra % 6) * k + (ca - n6) % k,
                                 st.n_img * 6 * k)
                Pc = Pc + K.segsum(v, slot, st.n_img * 6 * k).reshape(st.n_img, 6, k)
    return Pp, Pi, Pc


for _f, _v in ((lx.is_symmetric, True), (lx.is_positive_semidefinite, True),
               (lx.is_negative_semidefinite, False), (lx.is_diagonal, False),
               (lx.is_tridiagonal, False), (lx.has_unit_diagonal, False),
               (lx.is_lower_triangular, False), (lx.is_upper_triangular, False)):
    _f.register(ReducedCameraSystem)(lambda op, _v=_v: _v)
lx.linearise.register(ReducedCameraSystem)(lambda op: op)
lx.materialise.register(ReducedCameraSystem)(
    lambda op: lx.MatrixLinearOperator(op.as_matrix(), lx.positive_semidefinite_tag))
lx.diagonal.register(ReducedCameraSystem)(lambda op: jnp.diag(op.as_matrix()))


class _SymmetricSolver(lx.AbstractLinearSolver):
    """Shared lineax boilerplate of the solvers of the (symmetric) reduced camera system."""

    def transpose(self, state, options):
        return state, options

    def conj(self, state, options):
        return state, options

    def assume_full_rank(self):
        return True


class BandedCholesky(_SymmetricSolver):
    """Block-tridiagonal Cholesky of a `ReducedCameraSystem` in its plan's band order:
    factorisation and both triangular sweeps as lax.scans."""

    def init(self, operator, options: dict[str, Any]):
        if not isinstance(operator, ReducedCameraSystem) or not operator.st.band:
            raise ValueError("BandedCholesky needs a ReducedCameraSystem planned with a band "
                             "(SolveOptions(linear_solver='banded_cholesky')).")
        D, B = operator.band_blocks()
        tri = jax.scipy.linalg.solve_triangular
        bs = operator.st.band

        def fac(Lsub, x):
            Dk, Bk = x
            Lkk = jnp.linalg.cholesky(Dk - Lsub @ Lsub.T, symmetrize_input=False)
            Lnext = tri(Lkk, Bk.T, lower=True).T  # B_k L_kk^-T
            return Lnext, (Lkk, Lnext)

        _, (Ld, Ls) = jax.lax.scan(fac, jnp.zeros((bs, bs), D.dtype), (D, B))
        return Ld, Ls, operator.data.index.band_perm, bs, operator.st.n_c

    def compute(self, state, vector, options):
        Ld, Ls, perm, bs, n = state
        nb = Ld.shape[0]
        tri = jax.scipy.linalg.solve_triangular
        dtype = Ld.dtype
        bp = jnp.pad(vector[perm], (0, nb * bs - n)).reshape(nb, bs)
        Ls_prev = jnp.concatenate([jnp.zeros((1, bs, bs), dtype), Ls[:-1]])  # L_{k,k-1}

        def fwd(yprev, x):
            Lkk, Lkm, bk = x
            yk = tri(Lkk, bk - Lkm @ yprev, lower=True)
            return yk, yk

        _, yb = jax.lax.scan(fwd, jnp.zeros(bs, dtype), (Ld, Ls_prev, bp))

        def bwd(xnext, x):
            Lkk, Lnk, yk = x  # L_{k+1,k}
            xk = tri(Lkk, yk - Lnk.T @ xnext, lower=True, trans=1)
            return xk, xk

        _, xb = jax.lax.scan(bwd, jnp.zeros(bs, dtype), (Ld, Ls, yb), reverse=True)
        x = jnp.zeros(n, dtype).at[perm].set(xb.reshape(-1)[:n])
        return x, lx.RESULTS.successful, {}


class SchurJacobiPCG(_SymmetricSolver):
    """Preconditioned CG on a `ReducedCameraSystem` with its Schur-Jacobi preconditioner.
    Stops on Ceres's LM forcing (Nash & Sofer): i (Q_i - Q_{i-1}) / Q_i < eta with the
    quadratic model Q(x) = x^T S x / 2 - b^T x, or |r| <= eta |b|, or `max_steps`. An inexact
    step is the point of it, so reaching max_steps is not a failure."""

    eta: float = 0.1
    max_steps: int = 500

    def init(self, operator, options: dict[str, Any]):
        if not isinstance(operator, ReducedCameraSystem):
            raise ValueError("SchurJacobiPCG needs a ReducedCameraSystem operator.")
        return operator, operator.block_jacobi()

    def compute(self, state, vector, options):
        operator, precond = state
        b = vector
        dtype = b.dtype
        bnorm = jnp.sqrt(b @ b)
        eta = self.eta

        def cond(c):
            it, x, r, z, p, rz, q0, done = c
            return (it < self.max_steps) & ~done

        def body(c):
            it, x, r, z, p, rz, q0, done = c
            Ap = operator.mv(p)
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
        return x, lx.RESULTS.successful, {"num_steps": its}


class SchurReduction(eqx.Module):
    """The points eliminated at one damping: Vinv = (V + lam D_p)^-1 per point and the
    reduced camera system's right-hand side b = -(g_c - W V_lam^-1 g_p)."""

    Vinv: Float[Array, "n_pt 3 3"]
    b: Float[Array, " n_c"]
    lam: Float[Array, ""]


def eliminate_points(st: Structure, blocks: NormalBlocks, data: ProblemData,
                     lam) -> SchurReduction:
    """The first part of `schur_step`: invert the damped point blocks, reduce g."""
    idx = data.index
    lam = jnp.asarray(lam, blocks.gc.dtype)
    Vd = blocks.V + lam * jax.vmap(jnp.diag)(blocks.Dp)
    Vinv = K.inv3(Vd)
    q = jnp.einsum("pij,pj->pi", Vinv, blocks.gp)
    b = -(blocks.gc - to_flat(st, data, K.bmv(blocks.W, q[idx.obs_pt])))
    return SchurReduction(Vinv=Vinv, b=b, lam=lam)


def reduced_system(st: Structure, blocks: NormalBlocks, data: ProblemData,
                   red: SchurReduction) -> ReducedCameraSystem:
    """S of the blocks at red's damping, as the lineax operator the solvers take."""
    return ReducedCameraSystem(blocks=blocks, Vinv=red.Vinv, lam=red.lam, data=data, st=st)


def solve_reduced(st: Structure, blocks: NormalBlocks, data: ProblemData, red: SchurReduction,
                  solver, factor=None):
    """The rest of `schur_step`: solve S dc = b (factor: `solver.init` of the reduced system
    where the caller has it), then back-substitute the points. Returns (dc, dp)."""
    idx = data.index
    op = reduced_system(st, blocks, data, red)
    given = {} if factor is None else {"state": factor}
    # a singular / non-finite solve is not an error here: the trial is rejected by the trust
    # region (non-finite cost), or ends a Gauss-Newton solve as "nonfinite"
    dc = lx.linear_solve(op, red.b, solver, throw=False, **given).value
    dc = dc * blocks.cmask
    z = K.segsum(K.btv(blocks.W, K.ext(dc)[idx.obs_cols]), idx.obs_pt, st.n_pt)
    dp = -jnp.einsum("pij,pj->pi", red.Vinv, blocks.gp + z)
    dp = jnp.where(blocks.active[:, None], dp, 0.0)
    return dc, dp


def schur_step(st: Structure, blocks: NormalBlocks, data: ProblemData, lam, solver):
    """Solve the damped normal equations by eliminating the points; returns (dc, dp)."""
    return solve_reduced(st, blocks, data, eliminate_points(st, blocks, data, lam), solver)
