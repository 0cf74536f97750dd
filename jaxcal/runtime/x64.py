"""float64 guard: jaxcal never flips global JAX config at import; entry points call this."""

import jax

X64_MESSAGE = (
    "jaxcal needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) "
    "before creating arrays (the jaxcal CLI does this for you)."
)


def require_x64() -> None:
    """Raise RuntimeError unless jax_enable_x64 is on (bundle adjustment is float64 only)."""
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(X64_MESSAGE)


def cpu_sync_dispatch() -> None:
    """Run CPU computations on the calling thread (jax_cpu_enable_async_dispatch=False).
    JAX reads the flag when its backend starts: call this before the first computation.

    Why: the solve runs a few executables per Levenberg-Marquardt step (jaxcal.ba.execution.stepped).
    With asynchronous dispatch their outputs and temporaries are allocated on PJRT's worker
    threads, whose glibc arenas keep the freed blocks, so the peak RSS is higher than with
    the work on the calling thread (benchmarks/bal.py --async-dispatch). The steps synchronise
    on the host anyway (accept / stop), so little overlap is lost."""
    jax.config.update("jax_cpu_enable_async_dispatch", False)


def enable_x64_and_cache() -> None:
    """For CLI/examples only: switch x64 on, dispatch CPU work synchronously
    (`cpu_sync_dispatch`) and turn on the persistent compilation cache (JAXCAL_CACHE_DIR,
    default ~/.cache/jaxcal/jax; "none" turns it off). The host-stepped solve keeps its
    compiled phases in the same folder (`jaxcal.runtime.stored`), so a later run skips tracing."""
    import os

    jax.config.update("jax_enable_x64", True)
    cpu_sync_dispatch()
    cache = os.environ.get("JAXCAL_CACHE_DIR", os.path.expanduser("~/.cache/jaxcal/jax"))
    if cache.strip().lower() in ("", "none", "off"):  # JAXCAL_CACHE_DIR=none: no persistent cache
        return
    try:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    except Exception:  # pragma: no cover - older jax without these options
        pass
