"""`import_pycolmap()`: pycolmap without the fatal-signal handlers its import installs.

Importing pycolmap installs glog's failure signal handler (COLMAP's logging set-up) for
SIGSEGV, SIGABRT, SIGBUS, SIGILL, SIGFPE and SIGTERM. That handler prints a native stack
trace with `backtrace()`, which walks the stack through libgcc's unwinder, which takes the
unwinder's global lock. A fatal signal that arrives while the same thread already holds that
lock (a C++ exception being thrown, for instance XLA reporting a failed compile, whose unwind
itself faults) therefore never returns: the handler waits on a lock its own thread holds, and
the process hangs with every thread in a futex wait instead of crashing
(docs/guides/reliability.md has the stacks). With the handlers the process had before the
import, such a fault ends the process (with Python's faulthandler traceback where it is
enabled) and the failure is seen.

The handlers are saved and restored through libc's sigaction as opaque bytes, so whatever the
process had (the default action, faulthandler's handler, a user's) is what it keeps.
"""

from __future__ import annotations

import ctypes
import signal
import sys

# the signals glog's InstallFailureSignalHandler takes
FATAL_SIGNALS = tuple(getattr(signal, n) for n in
                      ("SIGSEGV", "SIGABRT", "SIGBUS", "SIGILL", "SIGFPE", "SIGTERM")
                      if hasattr(signal, n))
_SIGACTION_BYTES = 512  # larger than struct sigaction on every libc


def _libc():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc if hasattr(libc, "sigaction") else None
    except OSError:
        return None


def save_handlers(libc=None) -> dict[int, ctypes.Array] | None:
    """The current sigaction of each of FATAL_SIGNALS (opaque), or None without libc."""
    libc = libc or _libc()
    if libc is None:
        return None
    saved = {}
    for sig in FATAL_SIGNALS:
        buf = ctypes.create_string_buffer(_SIGACTION_BYTES)
        if libc.sigaction(int(sig), None, buf) == 0:
            saved[int(sig)] = buf
    return saved


def restore_handlers(saved: dict[int, ctypes.Array] | None, libc=None) -> None:
    """Put back the sigactions `save_handlers` returned."""
    libc = libc or _libc()
    if libc is None or not saved:
        return
    for sig, buf in saved.items():
        libc.sigaction(sig, buf, None)


def import_pycolmap():
    """`import pycolmap`, leaving the process's handlers of FATAL_SIGNALS as they were before
    the first import (module docstring)."""
    if "pycolmap" in sys.modules:
        return sys.modules["pycolmap"]
    libc = _libc()
    saved = save_handlers(libc)
    try:
        import pycolmap
    finally:
        restore_handlers(saved, libc)
    return pycolmap
