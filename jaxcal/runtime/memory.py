"""Process memory housekeeping.

XLA's compiler allocates many small blocks on the C heap; glibc keeps the freed ones mapped,
and the solve's large buffers (mmap'ed) never reuse them. Without a trim a large solve peaks
at the compiler's high-water mark plus the solve's buffers, instead of the larger of the two."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _libc_malloc_trim():
    name = ctypes.util.find_library("c")
    if not name:
        return None
    try:
        return ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to do
        return None


def trim_heap() -> bool:
    """Return freed C-heap memory to the OS (glibc `malloc_trim(0)`); False where unavailable."""
    fn = _libc_malloc_trim()
    if fn is None:
        return False
    fn(0)
    return True


def available_bytes() -> int | None:
    """Memory the OS can give this process now (Linux MemAvailable, bytes); None where unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None
