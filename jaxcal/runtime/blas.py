"""OpenBLAS threads around XLA's CPU solves.

On the CPU, jaxlib's LAPACK kernels (the `jnp.linalg.cholesky` of the dense and banded
reduced-camera-system solves) and the host sparse Cholesky (scipy's BLAS) call scipy's
OpenBLAS. After each call its worker threads spin for a while and take a core from XLA's own
thread pool, which runs the rest of the step; with one OpenBLAS thread the dense and the
sparse solves are faster on a small CPU (benchmarks/bal.py measures both).

`blas_threads(n)` sets every loaded OpenBLAS to n threads for a block and restores the
previous counts; where none is loaded (MKL, Accelerate, non-Linux) it does nothing.
JAXCAL_BLAS_THREADS=keep leaves the counts alone.
"""

from __future__ import annotations

import contextlib
import ctypes
import os

_FOUND: dict = {}  # path -> (get, set) of each OpenBLAS found so far


def _openblas_libs() -> list:
    """(get_num_threads, set_num_threads) of every OpenBLAS mapped into this process."""
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower()}
    except OSError:
        return []
    for path in sorted(p for p in paths if p.startswith("/") and p not in _FOUND):
        fns = None
        try:
            lib = ctypes.CDLL(path)
            for get_name, set_name in (("scipy_openblas_get_num_threads",
                                        "scipy_openblas_set_num_threads"),
                                       ("scipy_openblas_get_num_threads64_",
                                        "scipy_openblas_set_num_threads64_"),
                                       ("openblas_get_num_threads", "openblas_set_num_threads")):
                get, set_ = getattr(lib, get_name, None), getattr(lib, set_name, None)
                if get is not None and set_ is not None:
                    get.restype, get.argtypes = ctypes.c_int, []
                    set_.restype, set_.argtypes = None, [ctypes.c_int]
                    fns = (get, set_)
                    break
        except OSError:
            pass
        _FOUND[path] = fns
    return [fns for fns in _FOUND.values() if fns is not None]


@contextlib.contextmanager
def blas_threads(n: int):
    """Run the block with every loaded OpenBLAS at n threads (see module docstring)."""
    if os.environ.get("JAXCAL_BLAS_THREADS", "").strip().lower() == "keep":
        yield
        return
    libs = _openblas_libs()
    old = [get() for get, _ in libs]
    for _, set_ in libs:
        set_(n)
    try:
        yield
    finally:
        for (_, set_), k in zip(libs, old):
            set_(k)
