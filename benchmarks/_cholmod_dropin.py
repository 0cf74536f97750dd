"""`CholmodCholesky`: SuiteSparse's CHOLMOD (through `sparsax`) for the reduced camera system,
a drop-in for `jaxcal.ba.sparse.SparseCholesky` (the same lineax interface, the same COO input,
the same failure contract), as `benchmarks/cholmod.py` evaluates it.

It lives here, not in `jaxcal.ba`, because it is not adopted: the CHOLMOD that sparsax's
wheel bundles (on a single-threaded ATLAS, without METIS) factorises the UAV grids' systems
more slowly than `sparse.py` does as a solve runs it (`python -m benchmarks.cholmod`). A
CHOLMOD build on a tuned, threaded BLAS could change that; then this module moves to
`jaxcal/ba/cholmod.py` as it is (the import of `linear` becoming relative) and
`lm.make_linear_solver` returns it for "sparse_cholesky".

CHOLMOD is the field's sparse factor (Ceres's SPARSE_SCHUR uses it). sparsax keeps its
symbolic analysis per sparsity pattern (every LM trial of a solve has the same pattern, only
the values change), and its numeric factor per value set.

Why a `pure_callback` around sparsax's host entry point (`sparsax_cpp.solve_np`) and not its
XLA FFI custom call (`sparsax.solve`, which also runs inside `jax.jit`): the FFI call raises
from the XLA runtime when S is not positive definite, which aborts the whole jitted solve; an
LM trial must instead come back as NaNs with `RESULTS.singular`, so that the trial is rejected
as with the other solvers (`throw=False`). Both reach the same CHOLMOD factorisation; the
callback adds one host copy of the COO values, small next to the factorisation.

`selected_inverse` exposes CHOLMOD-factor based selected inversion (Takahashi's recurrence):
the entries of S^-1 on S's pattern, among them every camera's covariance block.
"""

from __future__ import annotations

import threading
import zlib
from collections import OrderedDict
from typing import Any

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

from jaxcal.ba.linear import ReducedCameraSystem, _SymmetricSolver

# sparsax keeps every sparsity pattern's analysis and factor for the life of the process; a
# process that adjusts many blocks of different structure (a sweep) would grow without bound,
# so its cache is dropped when more patterns than this have been seen (as jaxcal.ba.sparse's)
CACHE_SIZE = 2
_PATTERNS: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


class CholmodCholesky(_SymmetricSolver):
    """CHOLMOD's supernodal Cholesky of a `ReducedCameraSystem` on the host (module
    docstring). Works under jit and vmap (one host call per trial, `vmap_method="sequential"`)."""

    def init(self, operator, options: dict[str, Any]):
        if not isinstance(operator, ReducedCameraSystem):
            raise ValueError("CholmodCholesky needs a ReducedCameraSystem operator.")
        return operator.coo()

    def compute(self, state, vector, options):
        rows, cols, vals = state
        # CHOLMOD reads the upper triangle (row <= col) and sums duplicates; coo() emits every
        # contribution once in either orientation, so each goes to its upper position
        upper_r, upper_c = jnp.minimum(rows, cols), jnp.maximum(rows, cols)
        x = jax.pure_callback(_host_solve, jax.ShapeDtypeStruct(vector.shape, vector.dtype),
                              upper_r, upper_c, vals, vector, vmap_method="sequential")
        ok = jnp.all(jnp.isfinite(x))
        return x, lx.RESULTS.where(ok, lx.RESULTS.successful, lx.RESULTS.singular), {}


def _as_cholmod(rows, cols, vals):
    """(sparsax's extension, its int32 / float64 arrays), its cache bounded to the last
    CACHE_SIZE patterns."""
    import sparsax_cpp

    r, c = np.ascontiguousarray(rows, np.int32), np.ascontiguousarray(cols, np.int32)
    # a sampled checksum is enough: a collision only skips a clear (sparsax itself keys on the
    # whole pattern), and hashing all of a large block's entries on every trial is not free
    key = (r.shape[0], zlib.crc32(np.ascontiguousarray(r[::61])),
           zlib.crc32(np.ascontiguousarray(c[::61])))
    with _LOCK:
        if key in _PATTERNS:
            _PATTERNS.move_to_end(key)
        else:
            _PATTERNS[key] = None
            if len(_PATTERNS) > CACHE_SIZE:
                sparsax_cpp.clear_cache()
                _PATTERNS.clear()
                _PATTERNS[key] = None
    return sparsax_cpp, r, c, np.ascontiguousarray(vals, np.float64)


def _host_solve(rows, cols, vals, b):
    """x = S^-1 b, S from upper-triangle COO triplets; NaNs when S is not positive definite
    or has non-finite values (sparsax raises RuntimeError for both)."""
    b = np.asarray(b)
    if b.shape[0] == 0:
        return np.zeros_like(b)
    cpp, r, c, v = _as_cholmod(rows, cols, vals)
    if not np.all(np.isfinite(v)):
        return np.full_like(b, np.nan)
    try:
        x = cpp.solve_np(r, c, v, np.ascontiguousarray(b, np.float64), 0)  # 0: MODE_A, A x = b
    except RuntimeError:
        return np.full_like(b, np.nan)
    return np.asarray(x).astype(b.dtype, copy=False)


def selected_inverse(n: int, rows, cols, vals) -> np.ndarray:
    """(S^-1)[rows[k], cols[k]] for every COO entry of the SPD n x n S (host, numpy): the
    entries of the inverse on S's own pattern, from its CHOLMOD factor without the dense
    inverse. coo() triplets in either orientation are accepted (S is symmetric). Raises
    RuntimeError if S is not positive definite."""
    rows, cols = np.asarray(rows), np.asarray(cols)
    cpp, r, c, v = _as_cholmod(np.minimum(rows, cols), np.maximum(rows, cols), vals)
    return np.asarray(cpp.selinv_np(r, c, v, int(n)))
