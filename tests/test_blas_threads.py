"""jaxcal.runtime.blas: OpenBLAS threads around XLA's CPU solves (set for the block, then restored)."""

import jax.numpy as jnp
import pytest

from jaxcal.runtime.blas import _openblas_libs, blas_threads


def _counts():
    return [get() for get, _ in _openblas_libs()]


def test_blas_threads_sets_and_restores(monkeypatch):
    jnp.linalg.cholesky(jnp.eye(3)).block_until_ready()  # jaxlib's LAPACK: scipy's OpenBLAS
    before = _counts()
    if not before:
        pytest.skip("no OpenBLAS loaded in this process")
    with blas_threads(1):
        assert _counts() == [1] * len(before)
    assert _counts() == before
    with pytest.raises(RuntimeError):  # restored on errors too
        with blas_threads(1):
            raise RuntimeError("inside")
    assert _counts() == before
    monkeypatch.setenv("JAXCAL_BLAS_THREADS", "keep")
    with blas_threads(1):
        assert _counts() == before
