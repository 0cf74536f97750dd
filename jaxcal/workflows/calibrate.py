"""The choices `jaxcal calibrate` makes for a planar-target calibration (`jaxcal.calib` solves).

A calibration without a named model uses OpenCV's, so its files load in OpenCV as they are:
`DEFAULT_MODEL` (pinhole with radial and decentering distortion), or `FISHEYE_MODEL`
(equidistant projection with a polynomial in the angle) for a wide lens, which a pinhole's
radial polynomial does not fit.
"""

from __future__ import annotations

DEFAULT_MODEL = "OPENCV"
FISHEYE_MODEL = "OPENCV_FISHEYE"


def calibration_model(model: str | None = None, *, fisheye: bool = False):
    """The registered `CameraModel` a calibration uses: `model` when given, else
    `FISHEYE_MODEL` for a wide lens (`fisheye`) or `DEFAULT_MODEL`. ValueError for an unknown
    name (the registry's message, listing the models)."""
    from ..camera import get_model

    return get_model(model or (FISHEYE_MODEL if fisheye else DEFAULT_MODEL))
