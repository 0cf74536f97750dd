"""Shared CLI helpers: user-facing errors and safe output directories."""

from __future__ import annotations

import os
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
