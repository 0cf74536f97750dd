"""The readers' error type."""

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
