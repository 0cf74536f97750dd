"""Rotations (so3) and rigid transforms (rigid)."""

from . import so3 as so3
from .rigid import Rigid3 as Rigid3
from .rigid import camera_center as camera_center
