"""`CholmodCholesky`: SuiteSparse's CHOLMOD (through `sparsax`) for the reduced camera system,
a drop-in for `jaxcal.ba.sparse.SparseCholesky` (the same lineax interface, the same COO input,
the same failure contract).

CHOLMOD is the field's sparse factor (Ceres's SPARSE_SCHUR uses it): a fill-reducing ordering
and a supernodal factorisation on BLAS-3 in C, where `sparse.py` drives LAPACK from a Python
loop over the supernodes with a numpy extend-add between them. sparsax keeps CHOLMOD's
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

from typing import Any

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

from .linear import ReducedCameraSystem, _SymmetricSolver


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
    import sparsax_cpp

    return (sparsax_cpp, np.ascontiguousarray(rows, np.int32),
            np.ascontiguousarray(cols, np.int32), np.ascontiguousarray(vals, np.float64))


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
