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
