"""The selected inverse of the reduced camera system: S^-1 on the pattern of its sparse
Cholesky factor, for the posterior covariance of blocks too large for the dense inverse.

Takahashi, Fagan and Chin's recursion, by supernodes (as SuiteSparse's sparseinv does it):
with S = L L^T, a supernode's columns J and the rows R below them, L11 = L[J, J],
L21 = L[R, J] and T = L21 L11^-1,

    Z[R, J] = -Z[R, R] T,        Z[J, J] = L11^-T L11^-1 + T^T Z[R, R] T,

from the root down. Z[R, R] lies inside the parent's front (the rows of a child's front are
a subset of its parent's), so each supernode reads it from its parent's front through the
factorisation's own extend-add map: the work is one more pass of the factorisation's size,
and no entry outside L's pattern is formed. S's own pattern (every camera pair that shares
a point, every camera with its intrinsics) is inside L's, so every pose's 6 x 6 block, the
intrinsics, and the camera pairs a point's covariance needs are all there.

`SelectedCovariance` holds the result and reads like the dense S^-1 for index arrays
(`C[idx[:, :, None], idx[:, None, :]]`, `C[np.ix_(a, b)]`, `C.diagonal()`); the rare entry
outside the pattern (two intrinsic groups that share no point, say) is computed from the
factor by column solves.
"""

from __future__ import annotations

import jax
import numpy as np

from .sparse import SymbolicCholesky


def selected_inverse(an: SymbolicCholesky, vals: np.ndarray):
    """(zbuf, Ls): S^-1 on the factor's pattern, in the panels' layout (`an.slots` finds an
    entry; each supernode's diagonal block is stored whole), and the factor itself. Raises
    LinAlgError if S is not (numerically) positive definite."""
    from scipy.linalg.lapack import dtrtri

    Ls = an.factor(np.asarray(vals, np.float64))
    zbuf = np.zeros(an.total)
    fronts = {}  # supernode -> Z on its front (J + R), kept until its last child has read it
    left = [len(k) for k in an.kids]
    for s in range(an.num_supernodes - 1, -1, -1):
        L11, L21 = Ls[s]
        n_s, n_r = int(an.ns[s]), int(an.nr[s])
        Li, info = dtrtri(L11, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError("selected inverse: singular diagonal block")
        Li = np.tril(Li)
        ZD = Li.T @ Li
        o = an.offs[s] + n_s * n_s
        if n_r:
            p = int(an.sparent[s])
            Zrr = _gather(an, fronts[p], s)
            left[p] -= 1
            if not left[p]:
                del fronts[p]
            T = L21 @ Li
            ZB = -(Zrr @ T)
            ZD -= T.T @ ZB
            zbuf[o:an.offs[s + 1]] = ZB.T.reshape(-1)  # column-major (nr, ns)
        zbuf[an.offs[s]:o] = ZD.T.reshape(-1)
        if an.kids[s]:
            F = np.empty((n_s + n_r, n_s + n_r))
            F[:n_s, :n_s] = ZD
            if n_r:
                F[n_s:, :n_s] = ZB
                F[:n_s, n_s:] = ZB.T
                F[n_s:, n_s:] = Zrr
            fronts[s] = F
    return zbuf, Ls


def _gather(an: SymbolicCholesky, F: np.ndarray, s: int) -> np.ndarray:
    """Z[R_s, R_s] from the parent's front F (m, m) through the extend-add map of s: by
    g x g blocks where every node is a multiple of g columns (`SymbolicCholesky.g`),
    copying whole runs, else entry by entry."""
    if not an.g:
        rp = an.rel[s]
        return F[np.ix_(rp, rp)]
    g, rb = an.g, an.relb[s]
    L, mb = len(rb), F.shape[0] // g
    blocks = F.reshape(mb, g, mb, g)[rb[:, None], :, rb[None, :], :]  # (L, L, g, g)
    return blocks.transpose(0, 2, 1, 3).reshape(L * g, L * g)


class SelectedCovariance:
    """S^-1 (n, n) held on the factor's pattern (module docstring), zero on the held columns
    (cmask 0) and on the dump column n (so `C[cols]` with padded column lists reads 0 there,
    as `np.pad(S^-1, 1)` would). Indexing takes a pair of integer arrays (broadcast) or
    slices; `diagonal()` as an ndarray's."""

    def __init__(self, an: SymbolicCholesky, zbuf: np.ndarray, Ls, cmask: np.ndarray):
        self.an, self.zbuf, self.Ls = an, zbuf, Ls
        self.cmask = np.asarray(cmask, np.float64)
        self.n = an.n
        self.shape = (self.n, self.n)
        self.ndim = 2
        self._columns: dict[int, np.ndarray] = {}

    def _index(self, k):
        if isinstance(k, slice):
            return np.arange(self.n)[k]
        return np.asarray(k, np.int64)

    def __getitem__(self, key):
        if not (isinstance(key, tuple) and len(key) == 2):
            raise IndexError("SelectedCovariance takes C[rows, cols]")
        a, b = self._index(key[0]), self._index(key[1])
        if isinstance(key[0], slice) and isinstance(key[1], slice):
            a, b = a[:, None], b[None, :]
        a, b = np.broadcast_arrays(a, b)
        out = np.zeros(a.shape)
        real = (a < self.n) & (b < self.n)
        if not real.any():
            return out
        ra, rb = a[real], b[real]
        slot = self.an.slots(ra, rb)
        vals = np.where(slot >= 0, self.zbuf[np.maximum(slot, 0)], 0.0)
        miss = np.flatnonzero(slot < 0)
        if miss.size:  # outside the factor's pattern: from whole columns of S^-1
            self._solve_columns(np.unique(rb[miss]))
            for j in np.unique(rb[miss]):
                at = miss[rb[miss] == j]
                vals[at] = self._columns[int(j)][ra[at]]
        out[real] = vals * self.cmask[ra] * self.cmask[rb]
        return out

    def _solve_columns(self, js, chunk: int = 256) -> None:
        """Columns js of S^-1 by solves with the factor, `chunk` right-hand sides at a time
        (cached in self._columns)."""
        an = self.an
        js = [int(j) for j in js if int(j) not in self._columns]
        for k in range(0, len(js), chunk):
            part = js[k:k + chunk]
            X = np.zeros((self.n, len(part)), order="F")
            X[an.gpos[part], np.arange(len(part))] = 1.0
            an.backward(self.Ls, an.forward(self.Ls, X))
            cols = np.empty_like(X)
            cols[an.perm] = X
            for i, j in enumerate(part):
                self._columns[j] = cols[:, i].copy()

    def diagonal(self) -> np.ndarray:
        i = np.arange(self.n)
        return self[i, i]


def selected_covariance(n: int, rows, cols, vals, cmask) -> SelectedCovariance | None:
    """The `SelectedCovariance` of S given as COO triplets (`ReducedCameraSystem.coo()` at
    the solution, undamped, identity on the held columns); None where S is not positive
    definite. The symbolic analysis is the sparse solver's, cached per pattern."""
    from .sparse import analysis

    rows, cols = np.asarray(rows), np.asarray(cols)
    vals = np.asarray(vals, np.float64)
    if not np.all(np.isfinite(vals)):
        return None
    an = analysis(n, rows, cols)
    try:
        zbuf, Ls = selected_inverse(an, vals)
    except np.linalg.LinAlgError:
        return None
    return SelectedCovariance(an, zbuf, Ls, cmask)


# a leaf-free pytree, so `jax.tree_util.tree_map(np.asarray, out)` over a solve's output
# passes it through whole (an ndarray conversion would form the n x n inverse)
jax.tree_util.register_pytree_node(SelectedCovariance, lambda c: ((), c), lambda c, _: c)
