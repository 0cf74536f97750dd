"""Compiled phase sets of the host-stepped solve, kept on disk beside JAX's persistent
compilation cache, so that a later process skips tracing and lowering as well as compiling.

Why: JAX's own persistent cache is keyed by the lowered program, so a process that hits it
still traces and lowers every phase, which is most of a cached compile's time. Here one
file per (structure, options,
input shapes) holds the serialised executables (`jax.experimental.serialize_executable`).

Only where JAX's persistent cache is on (`jax_compilation_cache_dir`, which the CLI sets,
see `jaxcal.runtime.x64.enable_x64_and_cache`): the files go to its `jaxcal-stepped/` folder. The
key covers everything that shapes the executables: the structure, the options, the data's
tree and shapes, the source of the jaxcal package, the versions of jax, jaxlib, optimistix,
lineax and equinox, the device, XLA_FLAGS, the x64 flag and the host's CPU flags. A file
that cannot be read or loaded counts as absent (the phases are compiled and the file
written again); a stale key cannot match, it only misses. Sets that call back into Python
(the sparse Cholesky's host factorisation, verbose printing) are not stored: a callback
lives in the process that compiled it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import pickle
import platform
import re
from pathlib import Path

import jax
import jax.numpy as jnp
from jax.experimental import serialize_executable

from .._fileio import atomic_write_bytes

SUBDIR = "jaxcal-stepped"
FORMAT = 1


def folder() -> Path | None:
    """Where the phase sets go: None unless JAX's persistent compilation cache is on."""
    d = jax.config.jax_compilation_cache_dir
    return Path(d) / SUBDIR if d else None


def _cpu_flags() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next((line for line in f if line.startswith("flags")), "")
    except OSError:
        return platform.processor()


@functools.cache
def _environment() -> bytes:
    """What, beside the key's arguments, decides the compiled code (once per process)."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]  # the jaxcal package
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    versions = []
    for dist in ("jax", "jaxlib", "optimistix", "lineax", "equinox"):
        try:
            versions.append((dist, importlib.metadata.version(dist)))
        except importlib.metadata.PackageNotFoundError:
            versions.append((dist, None))
    dev = jax.devices()[0]
    h.update(repr((FORMAT, versions, dev.platform, dev.device_kind,
                   getattr(dev.client, "platform_version", ""),
                   os.environ.get("XLA_FLAGS", ""), jax.config.jax_enable_x64,
                   platform.machine(), _cpu_flags())).encode())
    return h.digest()


def key(st, options, treedef, leaves) -> str | None:
    """The file name of a phase set (hex digest); None where the cache is off or the static
    parts cannot be pickled (a user's term holding a function, say): no file then."""
    if folder() is None:
        return None
    avals = tuple((tuple(a.shape), str(a.dtype)) for a in leaves)
    try:
        static = pickle.dumps((st, options, treedef, avals), protocol=4)
    except Exception:  # unpicklable static data: no file
        return None
    h = hashlib.sha256(_environment())
    h.update(static)
    return h.hexdigest()


def _example(tree_def):
    # equinox's tree definitions do not survive pickling (an identity sentinel in their node
    # data), so a tree goes to disk as an example with integer leaves
    return jax.tree_util.tree_unflatten(tree_def, [0] * tree_def.num_leaves)


# custom calls a loaded executable may make: jaxlib's LAPACK / BLAS kernels, whose function
# table a process fills when it first lowers one of them (`_lapack_ready`). Anything else
# (a host callback: the sparse Cholesky, verbose printing) is not stored.
STORABLE_CALL = re.compile(r"(lapack|blas)_\w+")


@functools.cache
def _lapack_ready() -> None:
    """Lower (not compile) a tiny Cholesky and triangular solve: jaxlib fills its LAPACK
    function table while lowering them; a loaded executable that calls LAPACK before any
    lowering in the process crashes."""
    def f(a):
        return jax.scipy.linalg.solve_triangular(jnp.linalg.cholesky(a), a[0], lower=True)

    jax.jit(f).lower(jax.ShapeDtypeStruct((2, 2), jnp.float64))


def storable(exes: dict) -> bool:
    """Whether every custom call of the phase set is a LAPACK / BLAS kernel."""
    for exe in exes.values():
        for target in re.findall(r'custom_call_target="([^"]+)"', exe.as_text()):
            if not STORABLE_CALL.fullmatch(target):
                return False
    return True


def save(name: str, exes: dict) -> bool:
    """Write the phase set `exes` (phase -> jax.stages.Compiled) under `name`; False where
    the cache is off or the set is not storable (nothing is written then)."""
    d = folder()
    if d is None or not storable(exes):
        return False
    try:
        entries = {}
        for phase, exe in exes.items():
            payload, in_tree, out_tree = serialize_executable.serialize(exe)
            entries[phase] = (payload, _example(in_tree), _example(out_tree))
        blob = pickle.dumps((FORMAT, entries), protocol=4)
        atomic_write_bytes(d / f"{name}.pkl", blob)
    except Exception:  # a cache: an unserialisable executable or a full disk is no error
        return False
    return True


def load(name: str) -> dict | None:
    """The phase set stored under `name`, loaded onto the default device; None if absent or
    unreadable."""
    d = folder()
    if d is None:
        return None
    path = d / f"{name}.pkl"
    try:
        fmt, entries = pickle.loads(path.read_bytes())
        if fmt != FORMAT:
            return None
        _lapack_ready()
        return {phase: serialize_executable.deserialize_and_load(
                    payload, jax.tree_util.tree_structure(ex_in),
                    jax.tree_util.tree_structure(ex_out))
                for phase, (payload, ex_in, ex_out) in entries.items()}
    except FileNotFoundError:
        return None
    except Exception:  # a damaged or foreign file: compile instead
        return None
