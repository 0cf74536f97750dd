"""Atomic file writes: a temporary file in the target's directory, then os.replace, so a
reader never sees a half-written file and an interrupted write leaves the old file intact."""

from __future__ import annotations

import json
import os
import tempfile
import threading
from pathlib import Path

from ._json import to_json


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically (parent directories are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600: honour the umask like open()
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    """Write `obj` as indented, strict JSON atomically (through `jaxcal._json.to_json`: numpy
    and JAX values become plain Python, NaN/inf become null)."""
    atomic_write_text(path, json.dumps(to_json(obj), indent=2, allow_nan=False) + "\n")


def atomic_write_npy(path: str | os.PathLike, array) -> None:
    """Write `array` as a .npy file atomically (numpy's format, no pickles)."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


class OutputFolder:
    """Build an output folder aside and swap it in whole.

        with OutputFolder(out, overwrite) as tmp:   # tmp: a new sibling folder
            ... write everything into tmp ...
        # success: `out` is now the complete new result (an old `out` replaced, never merged);
        # an exception (Ctrl-C included): tmp is removed and an old `out` is untouched.

    `check()` (called on entry) refuses, before any work, an `out` that is a file or a
    non-empty folder without `overwrite`, and a parent folder that is not writable.
    """

    def __init__(self, out: str | os.PathLike, overwrite: bool = False):
        self.out = Path(out)
        self.overwrite = overwrite
        self.tmp: Path | None = None

    def check(self) -> None:
        """Refuse (ValueError, one line) what cannot become the result; creates nothing."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} exists and is not a folder.")
        if out.is_dir() and any(out.iterdir()) and not self.overwrite:
            raise ValueError(f"--out {out} exists and is not empty; pass --overwrite to replace it.")
        parent = out.absolute().parent
        base = parent  # the nearest existing ancestor: a missing parent is created in __enter__
        while not base.exists() and base != base.parent:
            base = base.parent
        if not base.is_dir():
            raise ValueError(f"--out {out}: {base} is a file, not a folder; choose another --out.")
        try:  # os.access says yes to root on /proc and read-only mounts: try it
            os.rmdir(tempfile.mkdtemp(dir=base, prefix=f".{out.name}.", suffix=".probe"))
        except OSError as e:
            raise ValueError(f"--out {out}: cannot write in {base} ({e.strerror or e}); "
                             f"choose another folder.") from None

    def __enter__(self) -> Path:
        self.check()
        parent = self.out.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ValueError(f"--out {self.out}: cannot create {parent} ({e.strerror or e}).") from None
        self.tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.out.name}.", suffix=".tmp"))
        os.chmod(self.tmp, 0o777 & ~_umask())
        with _LOCK:
            _BUILDING.add(self.tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        import shutil

        with _LOCK:
            _BUILDING.discard(self.tmp)
            if exc_type is not None:
                shutil.rmtree(self.tmp, ignore_errors=True)
                return False
            old = None
            if self.out.exists():
                old = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
                os.replace(self.out, old)
            os.replace(self.tmp, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False


_LOCK = threading.Lock()  # held while a folder is swapped in, so abandon_outputs never splits a swap
_BUILDING: set[Path] = set()  # temp folders of OutputFolders in progress


def abandon_outputs() -> None:
    """Remove every output folder still being built (for a process about to exit without
    unwinding, e.g. `jaxcal` answering Ctrl-C during a compile); finished ones stay. Holds the
    swap lock until the process ends, so no swap starts after it."""
    import shutil

    _LOCK.acquire(timeout=10)
    for tmp in list(_BUILDING):
        shutil.rmtree(tmp, ignore_errors=True)
    _BUILDING.clear()


def _umask() -> int:
    """The process umask, read without changing it where Linux allows (os.umask(0) and back
    would race with threads creating files meanwhile)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    m = os.umask(0)
    os.umask(m)
    return m
