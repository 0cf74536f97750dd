"""Shared CLI helpers: user-facing errors, safe output directories, atomic writes."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


class CLIError(Exception):
    """An error the CLI prints as one line (what, where, how to fix) and exits 2 on."""


def prepare_out_dir(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Create `path`; refuse a non-empty existing directory unless `overwrite`."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise CLIError(f"--out {out} exists and is not a directory.")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise CLIError(f"--out {out} exists and is not empty; pass --overwrite to replace its contents.")
    out.mkdir(parents=True, exist_ok=True)
    return out


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write `text` to `path` via a temporary file in the same directory and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
