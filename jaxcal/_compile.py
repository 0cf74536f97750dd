"""XLA compile settings for compile-dominated runs (the demo's quick mode, example 04)."""

from __future__ import annotations

import os

FAST_COMPILE_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def fast_compile() -> None:
    """Ask XLA:CPU for quick, unoptimised compiles. Pays off when a run is dominated by
    compiling one solve per block structure (`demo --quick`: 96 s -> 57 s CPU on the 2-core
    machine) and not when it solves many trials per compile (default demo: compile 100 -> 70 s
    but solves 121 -> 209 s). Only effective before JAX's backend starts;
    JAXCAL_XLA_OPTIMIZE=1 keeps XLA's defaults."""
    if os.environ.get("JAXCAL_XLA_OPTIMIZE") == "1":
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {FAST_COMPILE_FLAGS}".strip()
