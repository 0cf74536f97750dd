"""The compile cache of `solve`: per (what, structure, options, input shapes and shardings)
one compiled value (an XLA executable, or the host-stepped solve's set of phase executables),
built ahead of time on first use and kept for the process."""

from __future__ import annotations

import time

import jax

from .compile import compile_lowered, platform_of
from .memory import trim_heap

_COMPILED: dict = {}


def cached(what: str, build, st, options, *args):
    """`build(st, options, *args)` (whatever it compiles for these static arguments and
    input shapes), built on first use and kept; returns (value, build_s), build_s 0 on a hit."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    key = (what, st, options, treedef,
           tuple((a.shape, str(a.dtype), str(getattr(a, "sharding", ""))) for a in leaves))
    value = _COMPILED.get(key)
    if value is not None:
        return value, 0.0
    t0 = time.perf_counter()
    value = _COMPILED[key] = build(st, options, *args)
    return value, time.perf_counter() - t0


def compiled(what: str, jitted, st, options, *args):
    """The executable of `jitted(st, options, *args)` (st, options static), compiled on
    first use; returns (executable, compile_s), compile_s 0 on a hit."""

    def build(st, options, *args):
        exe = compile_lowered(jitted.lower(st, options, *args),
                              platform_of(jax.tree_util.tree_leaves(args)))
        trim_heap()  # the compiler's freed heap, before the run's buffers
        return exe

    return cached(what, build, st, options, *args)


def executables(what: str, st=None) -> list:
    """The cached executables of `what` (for structure `st` if given), oldest first."""
    return [exe for key, exe in _COMPILED.items()
            if key[0] == what and (st is None or key[1] == st)]
