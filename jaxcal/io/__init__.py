"""Readers and writers of bundle-adjustment problems (BAL; COLMAP in colmap.py).

Readers return `jaxcal.ba.BundleProblem` and raise `FormatError` (a ValueError) naming the
file, the line and the offending token, so a user can open the file at that line and fix it.
"""

from __future__ import annotations

import os


class FormatError(ValueError):
    """A malformed input file: ``"problem.txt:14: expected 4 values (camera point x y), got 3"``.

    Attributes: path (str), line (1-based int or None), token (the offending text or None).
    """

    def __init__(self, path: str | os.PathLike, line: int | None, message: str, token: str | None = None):
        self.path = str(path)
        self.line = line
        self.token = token
        where = f"{self.path}:{line}" if line is not None else self.path
        got = f" (got {token!r})" if token is not None else ""
        super().__init__(f"{where}: {message}{got}")


from .bal import read_bal as read_bal  # noqa: E402
from .bal import write_bal as write_bal  # noqa: E402
