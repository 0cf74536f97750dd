"""XLA compile settings: the options the solver's executables are compiled with
(`compile_lowered`), and quick compiles for compile-dominated runs (the demo's quick mode,
example 04)."""

from __future__ import annotations

import functools
import os

import jax
import numpy as np

# XLA:CPU (jaxlib 0.10) hands every reduction to a YNNPACK library call by default, one kernel
# of its own per reduction. The solver's reductions are over tiny axes (a 2 x 9 Jacobian's
# rows, a 3-vector's norm), which XLA's loop fusions would have folded into their neighbours,
# so the library calls only add per-kernel overhead (benchmarks/bal.py shows the solve time
# with and without). The list keeps YNNPACK's dot fusions, the other default.
CPU_COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_DOT"}


def compiler_options(platform: str) -> dict | None:
    """`CPU_COMPILER_OPTIONS` where they apply (for `jax.jit(..., compiler_options=)`): on
    CPU, unless XLA_FLAGS already sets the YNN fusion types or this jaxlib does not know the
    option (then None: XLA's defaults)."""
    if platform != "cpu" or "ynn_fusion_type" in os.environ.get("XLA_FLAGS", ""):
        return None
    return dict(CPU_COMPILER_OPTIONS) if _option_known() else None


@functools.cache
def _option_known() -> bool:
    """Whether this jaxlib compiles with the option (one tiny CPU compile per process)."""
    x = jax.device_put(np.zeros(2), jax.devices("cpu")[0])
    try:
        jax.jit(lambda v: v.sum()).lower(x).compile(compiler_options=CPU_COMPILER_OPTIONS)
    except Exception as e:  # JaxRuntimeError (XlaRuntimeError before jax 0.5)
        if "xla_cpu_experimental_ynn_fusion_type" not in str(e):
            raise
        return False
    return True


def compile_lowered(lowered, platform: str):
    """`lowered.compile()` with `compiler_options(platform)`."""
    options = compiler_options(platform)
    return lowered.compile(compiler_options=options) if options else lowered.compile()


def platform_of(leaves) -> str:
    """The platform of the first array among `leaves` (JAX's default backend if none)."""
    for leaf in leaves:
        devices = getattr(leaf, "devices", None)
        if callable(devices):
            return next(iter(devices())).platform
    return jax.default_backend()


FAST_COMPILE_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def fast_compile() -> None:
    """Ask XLA:CPU for quick, unoptimised compiles. Pays off when a run is dominated by
    compiling one solve per block structure (`demo --quick`), and not when it solves many
    trials per compile (the default demo: the unoptimised solves cost more than the compile
    saves). Only effective before JAX's backend starts;
    JAXCAL_XLA_OPTIMIZE=1 keeps XLA's defaults."""
    if os.environ.get("JAXCAL_XLA_OPTIMIZE") == "1":
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {FAST_COMPILE_FLAGS}".strip()
