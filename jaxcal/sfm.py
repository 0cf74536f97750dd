"""Moved to `jaxcal.workflows.sfm`; these names stay importable from here for existing scripts."""

from .workflows.sfm import IMAGE_EXT as IMAGE_EXT
from .workflows.sfm import sfm as sfm
