"""Undistorted pinhole models (COLMAP SIMPLE_PINHOLE, PINHOLE)."""

from ._project import perspective_model
from ._registry import register_model


def _identity(extra, xy):
    """No distortion."""
    return xy


SIMPLE_PINHOLE = register_model(
    perspective_model("SIMPLE_PINHOLE", ("f", "cx", "cy"), _identity, focal_names=("f",),
                      doc="Pinhole, one focal length f (px), principal point cx, cy (px).")
)
PINHOLE = register_model(
    perspective_model("PINHOLE", ("fx", "fy", "cx", "cy"), _identity,
                      doc="Pinhole, focal lengths fx, fy (px), principal point cx, cy (px).")
)
