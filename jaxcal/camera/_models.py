"""Imports every model module so that each registers itself (one family per file)."""

from . import pinhole, radial, opencv, bal  # noqa: F401
