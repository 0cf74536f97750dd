"""The compile cache of `solve`: per (what, structure, options, input shapes and shardings)
one compiled value (an XLA executable, or the host-stepped solve's set of phase executables),
built ahead of time on first use and kept, least recently used first out.

The cache is bounded because every executable XLA:CPU loads holds memory maps of its own
(its code and data sections), and a process has at most `vm.max_map_count` of them (Linux).
A long research script or test session that compiles many problem structures would
otherwise reach that limit; XLA's next compile then fails inside the JIT's allocator, and in
jaxlib that failure ends the process (docs/guides/reliability.md). So the cache keeps at most
`MAX_ENTRIES` values, and before each build it checks the process's maps: above
`MAP_SHARE` of the limit it drops the older half of its entries and JAX's own caches."""

from __future__ import annotations

import gc
import time
import warnings
from collections import OrderedDict

import jax

from .compile import compile_lowered, platform_of
from .memory import trim_heap

MAX_ENTRIES = 64  # compiled values kept (a stepped solve's value is a set of ~10 executables)
MAP_SHARE = 0.5  # of vm.max_map_count: above it, the caches are cleared before a build

_COMPILED: OrderedDict = OrderedDict()
_BUILT: set = set()  # every key built in this process (kept or since evicted)
_WARNED = [False]


def map_usage() -> tuple[int, int] | None:
    """(memory maps this process holds, the kernel's per-process limit vm.max_map_count);
    None where /proc does not tell (not Linux)."""
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            limit = int(f.read())
        with open("/proc/self/maps", "rb") as f:
            used = sum(1 for _ in f)
    except (OSError, ValueError):
        return None
    return used, limit


def _relieve_map_pressure() -> None:
    """Clear the older half of the cache and JAX's caches when the process's memory maps are
    above MAP_SHARE of the limit (module docstring); warns once per process."""
    usage = map_usage()
    if usage is None or usage[0] <= MAP_SHARE * usage[1]:
        return
    for _ in range(len(_COMPILED) // 2 or len(_COMPILED)):
        _COMPILED.popitem(last=False)
    jax.clear_caches()
    gc.collect()
    after = map_usage() or usage
    if not _WARNED[0]:
        _WARNED[0] = True
        warnings.warn(
            f"jaxcal: this process held {usage[0]} memory maps of the {usage[1]} the kernel "
            f"allows (vm.max_map_count), most of them compiled programs; the older compiled "
            f"solvers and JAX's caches were dropped ({after[0]} maps now), so solves of those "
            f"structures compile again. Raising vm.max_map_count (sysctl) avoids it.",
            RuntimeWarning, stacklevel=4)


def cached(what: str, build, st, options, *args):
    """`build(st, options, *args)` (whatever it compiles for these static arguments and
    input shapes), built on first use and kept (module docstring); returns (value, build_s),
    build_s 0 on a hit."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    key = (what, st, options, treedef,
           tuple((a.shape, str(a.dtype), str(getattr(a, "sharding", ""))) for a in leaves))
    value = _COMPILED.get(key)
    if value is not None:
        _COMPILED.move_to_end(key)
        return value, 0.0
    _relieve_map_pressure()
    t0 = time.perf_counter()
    value = build(st, options, *args)
    _COMPILED[key] = value
    _BUILT.add(key)
    while len(_COMPILED) > MAX_ENTRIES:
        _COMPILED.popitem(last=False)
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


def built_keys(whats: tuple[str, ...]) -> set:
    """The cache keys of every value of these kinds built in this process, kept or evicted."""
    return {k for k in _BUILT if k[0] in whats}


def clear() -> None:
    """Forget every compiled value (benchmarks that time compiles anew)."""
    _COMPILED.clear()
