"""Imports every model module so that each registers itself (one family per file)."""

from . import pinhole, radial, opencv, fisheye, fov, division, eucm, equirectangular  # noqa: F401
from . import metashape, brown, bal  # noqa: F401
from . import mei, ocam  # noqa: F401
