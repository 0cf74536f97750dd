"""Atomic file writes: a temporary file in the target's directory, then os.replace, so a
reader never sees a half-written file and an interrupted write leaves the old file intact."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from ._json import to_json


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically (parent directories are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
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
        out = self.out
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} exists and is not a folder.")
        if out.exists() and any(out.iterdir()) and not self.overwrite:
            raise ValueError(f"--out {out} exists and is not empty; pass --overwrite to replace it.")
        parent = out.resolve().parent
        parent.mkdir(parents=True, exist_ok=True)
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ValueError(f"--out {out}: cannot write in {parent}; choose another folder.")

    def __enter__(self) -> Path:
        self.check()
        parent = self.out.resolve().parent
        self.tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.out.name}.", suffix=".tmp"))
        os.chmod(self.tmp, 0o777 & ~_umask())
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        import shutil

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


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m
