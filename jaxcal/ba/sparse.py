"""`SparseCholesky`: a host supernodal Cholesky of the reduced camera system, called from
inside the jitted solve through `jax.pure_callback` (`SolveOptions(linear_solver=
"sparse_cholesky")`; Ceres's SPARSE_SCHUR).

For 2-D blocks (UAV grids, unordered collections) the band of S is a whole strip wide in any
1-D order, so neither the dense nor the banded factorisation fits; a fill-reducing order and a
supernodal factorisation do (solver-notes section 6). The solve takes S as COO triplets
(`ReducedCameraSystem.coo()`, duplicates summed) and, on the host:

* once per sparsity pattern (cached; every LM trial of a solve, and every solve of a block
  structure, has the same pattern, only the values change), the symbolic analysis:
  supervariables (columns with identical patterns: a BAL image's 6 + 3 columns), minimum
  degree on their graph, the elimination tree in postorder, fundamental supernodes merged
  by relaxed amalgamation (some explicit zeros in exchange for wide dense blocks), and for
  every COO entry the slot in the supernodes' dense column panels it is summed into;
* per call, the numeric work only: one `np.bincount` sums the duplicates straight into the
  supernodes' panels (`coo()` emits every contribution once, in either orientation; a
  triplet is added at its lower-triangle position, so (r, c) and (c, r) are one entry,
  and a one-sided one the symmetric part); then a multifrontal factorisation with
  LAPACK/BLAS on the dense fronts (potrf, trsm, syrk; each child's update extend-added into
  its parent's front, by g x g blocks when every supervariable is a multiple of g columns),
  the forward sweep fused into it, and the backward sweep.

Why not cholespy: its CPU path is CHOLMOD's *simplicial* LL^T, redoes the ordering and
symbolic analysis on every call, has no way to keep it, and sorts/reallocates a CSC input's
buffers in place, so it was several times slower on the benchmark blocks; scipy's SuperLU
(`splu`) and a dense LAPACK Cholesky were slower too (benchmarks/bal.py --linear-solver). Only numpy and
scipy (already dependencies) are used.

A factorisation that fails (not positive definite, non-finite values) returns NaNs and
`RESULTS.singular`: the LM trial is rejected, as with the other solvers (`throw=False`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

from .linear import ReducedCameraSystem, _SymmetricSolver
from .ordering import amalgamate as _amalgamate
from .ordering import elimination_tree as _elimination_tree
from .ordering import minimum_degree as _minimum_degree
from .ordering import postorder as _postorder

CACHE_SIZE = 2  # sparsity patterns kept (each ~ 16 bytes per COO entry)


class SparseCholesky(_SymmetricSolver):
    """Supernodal sparse Cholesky of a `ReducedCameraSystem` on the host (module docstring).
    Works under jit and vmap (one host call per trial, `vmap_method="sequential"`)."""

    def init(self, operator, options: dict[str, Any]):
        if not isinstance(operator, ReducedCameraSystem):
            raise ValueError("SparseCholesky needs a ReducedCameraSystem operator.")
        return operator.coo()

    def compute(self, state, vector, options):
        rows, cols, vals = state
        x = jax.pure_callback(_host_solve, jax.ShapeDtypeStruct(vector.shape, vector.dtype),
                              rows, cols, vals, vector, vmap_method="sequential")
        ok = jnp.all(jnp.isfinite(x))
        return x, lx.RESULTS.where(ok, lx.RESULTS.successful, lx.RESULTS.singular), {}


# ----------------------------------------------------------------------------- host side

_CACHE: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


def _host_solve(rows, cols, vals, b):
    b = np.asarray(b)
    n = b.shape[0]
    if n == 0:
        return np.zeros_like(b)
    an = analysis(n, np.asarray(rows), np.asarray(cols))
    vals = np.asarray(vals, np.float64)
    if not np.all(np.isfinite(vals)):
        return np.full_like(b, np.nan)
    try:
        x = an.solve(vals, np.asarray(b, np.float64))
    except np.linalg.LinAlgError:
        return np.full_like(b, np.nan)
    return x.astype(b.dtype, copy=False)


def analysis(n: int, rows: np.ndarray, cols: np.ndarray) -> "SymbolicCholesky":
    """The cached symbolic analysis of the n x n pattern (rows, cols)."""
    key = (n, rows.shape[0])
    with _LOCK:
        for k, an in _CACHE.items():
            if k == key and np.array_equal(an.rows, rows) and np.array_equal(an.cols, cols):
                _CACHE.move_to_end(k)
                return an
    an = SymbolicCholesky(n, rows, cols)
    with _LOCK:
        _CACHE[key] = an  # a pattern of the same size replaces the older one
        _CACHE.move_to_end(key)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return an


def _unique(a):
    """Sorted unique values (a sort: numpy's hash-based np.unique is slower on int64 keys)."""
    a = np.sort(a)
    return a[np.concatenate([[True], a[1:] != a[:-1]])] if a.size else a


def _supervariables(n, a, b):
    """Column -> supervariable id: columns with identical symmetric patterns (diagonal
    included), found by two random 64-bit hashes of the pattern; numbered by first column.
    a < b: the off-diagonal pattern's unique pairs. (A hash collision would only merge two
    supervariables: the factorisation then stores a few explicit zeros and stays exact.)"""
    rng = np.random.default_rng(0x5EED)
    hashes = [(1 + np.bincount(a, minlength=n) + np.bincount(b, minlength=n)).astype(np.uint64)]
    for _ in range(2):
        w = rng.integers(0, 2 ** 63, n, dtype=np.uint64)
        h = w.copy()
        np.add.at(h, a, w[b])
        np.add.at(h, b, w[a])
        hashes.append(h)
    order = np.lexsort(hashes[::-1])
    h = np.stack(hashes, 1)[order]
    new = np.concatenate([[True], np.any(h[1:] != h[:-1], axis=1)])
    grp = np.empty(n, np.int64)
    grp[order] = np.cumsum(new) - 1
    first = np.full(grp.max() + 1, n, np.int64)
    np.minimum.at(first, grp, np.arange(n))
    rank = np.empty_like(first)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[grp]


def _off_diagonal_pattern(n, rows, cols):
    """The unique off-diagonal positions (lower, upper pairs) of COO rows /
    cols of an n x n symmetric matrix. Temporaries are dropped as soon as they are used:
    this runs inside the solve, beside XLA's buffers, and each COO-length int64 array is
    large on a large block."""
    lo = np.minimum(rows, cols).astype(np.int64)
    lo *= n
    lo += np.maximum(rows, cols)
    kl = _unique(lo)
    del lo
    pa, pb = kl // n, kl % n
    del kl
    off = pa != pb
    return pa[off], pb[off]


def _node_graph(n, pa, pb):
    """Supervariables ("nodes", columns of identical pattern): (node of each column, number
    of nodes, columns per node, the node graph's adjacency lists)."""
    node = _supervariables(n, pa, pb)
    nn = int(node.max()) + 1
    size = np.bincount(node, minlength=nn)
    ea, eb = node[pa], node[pb]
    off = ea != eb
    ek = _unique(np.minimum(ea[off], eb[off]) * nn + np.maximum(ea[off], eb[off]))
    ea, eb = ek // nn, ek % nn
    na = np.concatenate([ea, eb])
    o = np.argsort(na, kind="stable")
    na, nb = na[o], np.concatenate([eb, ea])[o]
    split = np.searchsorted(na, np.arange(nn + 1))
    return node, nn, size, [nb[split[i]:split[i + 1]] for i in range(nn)]


def _front_rows(S, slast, node_start, post, ppos, struct):
    """Per supernode, the sorted scalar rows below its diagonal block."""
    R = []
    for s in range(S):
        st = struct[post[slast[s]]]
        if st:
            R.append(np.sort(np.concatenate([np.arange(node_start[ppos[v]],
                                                       node_start[ppos[v] + 1])
                                             for v in st])))
        else:
            R.append(np.zeros(0, np.int64))
    return R


def _extend_add_maps(S, sparent, nr, R, c0, c1, ns):
    """Extend-add maps: each child's rows -> positions in its parent's front; (rel, kcut:
    how many of them fall in the parent's diagonal block, kids per supernode)."""
    rel, kcut = [None] * S, np.zeros(S, np.int64)
    kids = [[] for _ in range(S)]
    for s in range(S):
        p = sparent[s]
        if p < 0 or nr[s] == 0:
            continue
        kids[p].append(s)
        Rs = R[s]
        inside = Rs < c1[p]
        k = int(inside.sum())
        rp = np.empty(len(Rs), np.int64)
        rp[:k] = Rs[:k] - c0[p]
        rp[k:] = ns[p] + np.searchsorted(R[p], Rs[k:])
        rel[s], kcut[s] = rp, k
    return rel, kcut, kids


def _coo_slots(n, rows, cols, gpos, S, R, c0, c1, ns, nr, offs, checked=False):
    """COO entry -> slot of its (lower, permuted) position in the panels. A supernode's
    panel is two column-major blocks: its diagonal block D (ns x ns) at offs, then the rows
    below it, B (nr x ns), so LAPACK/BLAS factor both in place. checked: -1 for an entry
    outside the factor's pattern (the COO entries of S are all inside it)."""
    gpos = gpos.astype(np.int32 if n < 2 ** 31 else np.int64)
    lo, hi = gpos[rows], gpos[cols]
    swap = lo > hi  # to column, row (row >= column)
    lo[swap], hi[swap] = hi[swap], lo[swap]
    del swap
    sn_col = np.repeat(np.arange(S, dtype=np.int32), ns)[lo]
    roff = np.concatenate([[0], np.cumsum(nr)])
    Rall = np.concatenate(R) if S else np.zeros(0, np.int64)
    rkey = np.repeat(np.arange(S), nr) * n + Rall
    below = hi >= c1[sn_col]
    lo -= c0[sn_col]  # the column within its supernode
    slot = offs[sn_col] + lo.astype(np.int64) * ns[sn_col] + (hi - c0[sn_col])
    if below.any():
        sb = sn_col[below].astype(np.int64)
        key = sb * n + hi[below]
        at = np.searchsorted(rkey, key)
        j = at - roff[sb]  # row within B
        slot[below] = offs[sb] + ns[sb] ** 2 + lo[below] * nr[sb] + j
        if checked:
            inside = np.take(rkey, np.minimum(at, len(rkey) - 1), mode="clip") == key
            slot[np.flatnonzero(below)[~inside]] = -1
    return slot


def _tri(L, b, trans):
    """L^-1 b (trans 0) or L^-T b (trans 1) for a lower-triangular L, b (m,) or (m, k)."""
    from scipy.linalg.blas import dtrsm, dtrsv

    if b.ndim == 1:
        return dtrsv(L, b, lower=1, trans=trans)
    return dtrsm(1.0, L, b, lower=1, trans_a=trans)


class SymbolicCholesky:
    """The pattern-only part of the factorisation (module docstring), and `solve`."""

    def __init__(self, n, rows, cols):
        self.n = n
        self.rows = np.array(rows, copy=True)
        self.cols = np.array(cols, copy=True)
        pa, pb = _off_diagonal_pattern(n, self.rows, self.cols)
        node, nn, size, adj = _node_graph(n, pa, pb)
        del pa, pb

        # order, elimination tree and column structures (node level), then its postorder
        order = _minimum_degree(adj, size)
        parent, struct = _elimination_tree(adj, order, nn)
        post = _postorder(order, parent, nn)
        ppos = np.empty(nn, np.int64)
        ppos[post] = np.arange(nn)
        ssize = size[post]  # node sizes in postorder
        nstruct = np.array([len(struct[v]) for v in post])
        # scalar row count below each node column
        rcount = np.array([int(size[list(struct[v])].sum()) if struct[v] else 0 for v in post])
        par_p = np.where(parent[post] >= 0, ppos[np.maximum(parent[post], 0)], -1)
        sfirst, slast, sparent = _amalgamate(ssize, nstruct, rcount, par_p, nn)
        S = len(sfirst)

        # scalar permutation: nodes in postorder, each node's columns ascending
        cols_of_node = np.argsort(node, kind="stable")
        nstart = np.concatenate([[0], np.cumsum(size)])
        perm = np.concatenate([cols_of_node[nstart[v]:nstart[v + 1]] for v in post])
        gpos = np.empty(n, np.int64)
        gpos[perm] = np.arange(n)
        node_start = np.concatenate([[0], np.cumsum(ssize)])  # postordered node -> scalar
        c0 = node_start[sfirst]
        c1 = node_start[slast + 1]
        ns = c1 - c0
        R = _front_rows(S, slast, node_start, post, ppos, struct)
        nr = np.array([len(x) for x in R], np.int64)
        m = ns + nr
        rel, kcut, kids = _extend_add_maps(S, sparent, nr, R, c0, c1, ns)
        offs = np.concatenate([[0], np.cumsum(m * ns)])
        self.slot = _coo_slots(n, self.rows, self.cols, gpos, S, R, c0, c1, ns, nr, offs)
        self.gpos, self.sparent = gpos, sparent
        self.total = int(offs[-1])
        self.perm, self.c0, self.c1, self.ns, self.nr = perm, c0, c1, ns, nr
        self.R, self.rel, self.kcut, self.kids, self.offs = R, rel, kcut, kids, offs
        # every node a multiple of g columns (g = their gcd; a BAL image: 6 + 3, images of
        # identical patterns merged: 18): every front and every extend-add map is made of
        # whole g-blocks, so the extend-add moves g x g blocks
        g = int(np.gcd.reduce(size)) if nn else 0
        g = g if g > 1 else 0
        if g and not all(x is None or (len(x) % g == 0 and np.all(x.reshape(-1, g) == (
                x[::g, None] // g) * g + np.arange(g))) for x in rel):
            g = 0  # (cannot happen for whole nodes; checked rather than assumed)
        self.g = g
        self.relb = [None if x is None else x[::g] // g for x in rel] if g else None
        self.num_supernodes = S
        self.num_nodes = nn
        self.flops = float(np.sum(ns.astype(float) ** 3 / 3 + nr * ns.astype(float) ** 2
                                  + nr.astype(float) ** 2 * ns))
        self.nnz_factor = int(np.sum(ns * (ns + 1) // 2 + ns * nr))

    def _extend_add_elements(self, s, D, B, Q, pending):
        """The children's updates into front s (D: its diagonal block, B: the rows below,
        Q: its own update) entry by entry (np.ix_)."""
        n_s = int(self.ns[s])
        for ch in self.kids[s]:
            U = pending.pop(ch)
            rp, k = self.rel[ch], int(self.kcut[ch])
            rin, rout = rp[:k], rp[k:] - n_s
            if k:
                D[np.ix_(rin, rin)] += U[:k, :k]
                B[np.ix_(rout, rin)] += U[k:, :k]
            if k < len(rp):
                Q[np.ix_(rout, rout)] += U[k:, k:]

    def _extend_add_blocks(self, s, D, B, Q, pending):
        """The children's updates into front s by g x g blocks (see __init__): D (ns, ns),
        B (nr, ns) and Q (nr, nr) are transposes of C-ordered buffers, viewed as [col block,
        col, row block, row]; numpy's advanced indexing then copies whole g-runs, much faster
        than an element-wise np.ix_ extend-add."""
        g, n_s = self.g, int(self.ns[s])
        D4 = D.T.reshape(n_s // g, g, n_s // g, g)
        B4 = B.T.reshape(n_s // g, g, B.shape[0] // g, g)
        Q4 = Q.T.reshape(Q.shape[0] // g, g, Q.shape[0] // g, g) if Q is not None else None
        for ch in self.kids[s]:
            U = pending.pop(ch)  # Fortran-ordered: U.T is a C-ordered view
            rb, kb = self.relb[ch], int(self.kcut[ch]) // g
            L = len(rb)
            U4 = U.T.reshape(L, g, L, g)  # [col block, col, row block, row]
            rin, rout = rb[:kb], rb[kb:] - n_s // g
            if kb:
                D4[rin[:, None], :, rin[None, :], :] += U4[:kb, :, :kb].transpose(0, 2, 1, 3)
            if kb < L:
                if kb:
                    B4[rin[:, None], :, rout[None, :], :] += \
                        U4[:kb, :, kb:].transpose(0, 2, 1, 3)
                Q4[rout[:, None], :, rout[None, :], :] += U4[kb:, :, kb:].transpose(0, 2, 1, 3)

    def slots(self, rows, cols):
        """Slots in the panels' layout of the entries (rows, cols) (original column numbers,
        any shape; either triangle): -1 where the entry is outside the factor's pattern."""
        r, c = np.broadcast_arrays(np.asarray(rows, np.int64), np.asarray(cols, np.int64))
        out = _coo_slots(self.n, r.reshape(-1), c.reshape(-1), self.gpos, self.num_supernodes,
                         self.R, self.c0, self.c1, self.ns, self.nr, self.offs, checked=True)
        return out.reshape(r.shape)

    def factor(self, vals, x=None):
        """The numeric factor of the pattern's values `vals`: per supernode (L11 (ns, ns)
        lower, L21 (nr, ns)), in postorder. With x (n,) in the factor's order, the forward
        sweep L y = x is fused in (x is overwritten by y). Raises LinAlgError if S is not
        (numerically) positive definite."""
        from scipy.linalg.blas import dsyrk, dtrsm, dtrsv
        from scipy.linalg.lapack import dpotrf

        buf = np.bincount(self.slot, weights=vals, minlength=self.total)
        c0, c1, ns, nr, offs = self.c0, self.c1, self.ns, self.nr, self.offs
        pending = {}
        Ls = []
        for s in range(self.num_supernodes):
            n_s, n_r = int(ns[s]), int(nr[s])
            o = offs[s] + n_s * n_s
            D = buf[offs[s]:o].reshape(n_s, n_s).T  # column-major views of the panel
            B = buf[o:offs[s + 1]].reshape(n_s, n_r).T
            Q = np.zeros((n_r, n_r), order="F") if n_r else None
            if self.g:
                self._extend_add_blocks(s, D, B, Q, pending)
            else:
                self._extend_add_elements(s, D, B, Q, pending)
            L11, info = dpotrf(D, lower=1, clean=0, overwrite_a=1)  # in place
            if info != 0:
                raise np.linalg.LinAlgError("sparse Cholesky: not positive definite")
            if x is not None:
                xs = dtrsv(L11, x[c0[s]:c1[s]], lower=1)
                x[c0[s]:c1[s]] = xs
            if n_r:
                L21 = dtrsm(1.0, L11, B, side=1, lower=1, trans_a=1, overwrite_b=1)
                if x is not None:
                    x[self.R[s]] -= L21 @ xs
                pending[s] = dsyrk(-1.0, L21, beta=1.0, c=Q, lower=1, overwrite_c=1)
            else:
                L21 = None
            Ls.append((L11, L21))
        return Ls

    def backward(self, Ls, x):
        """L^T z = x in place for x (n,) or (n, k) in the factor's order (after `factor`'s
        sweep)."""
        for s in range(self.num_supernodes - 1, -1, -1):
            L11, L21 = Ls[s]
            xs = x[self.c0[s]:self.c1[s]]
            if L21 is not None:
                xs = xs - L21.T @ x[self.R[s]]
            x[self.c0[s]:self.c1[s]] = _tri(L11, xs, trans=1)
        return x

    def forward(self, Ls, x):
        """L y = x in place for x (n,) or (n, k) in the factor's order."""
        for s in range(self.num_supernodes):
            L11, L21 = Ls[s]
            xs = _tri(L11, x[self.c0[s]:self.c1[s]], trans=0)
            x[self.c0[s]:self.c1[s]] = xs
            if L21 is not None:
                x[self.R[s]] -= L21 @ xs
        return x

    def solve(self, vals, b):
        """x = S^-1 b for the values `vals` of the pattern. Raises LinAlgError if S is not
        (numerically) positive definite."""
        x = b[self.perm]
        Ls = self.factor(vals, x)
        self.backward(Ls, x)
        out = np.empty_like(x)
        out[self.perm] = x
        return out
