"""EXIF camera priors: focal length in pixels and GPS position (for `jaxcal sfm`).

The focal length in pixels comes, in order of preference, from
1. FocalLength (mm) and FocalPlaneXResolution (px per FocalPlaneResolutionUnit),
2. FocalLength (mm) and the sensor width of a known camera model (`SENSOR_WIDTH_MM`),
3. FocalLengthIn35mmFilm: f_px = f35 * diagonal_px / 43.27 (the 35 mm diagonal, as the
   35 mm equivalent is defined for crops of any aspect ratio),
and is None otherwise (COLMAP then guesses 1.2 * max(width, height)).
"""

from __future__ import annotations

import dataclasses
import math
import os

# Sensor widths (mm) of common survey-drone cameras (EXIF Model), 4:3 full sensor width.
SENSOR_WIDTH_MM = {
    "FC300S": 6.17, "FC300X": 6.17, "FC300C": 6.17, "FC330": 6.17, "FC220": 6.17, "FC350": 6.17,
    "FC6310": 13.2, "FC6310S": 13.2, "FC6310R": 13.2, "L1D-20C": 13.2, "FC6510": 13.2,
    "FC7203": 6.3, "FC3170": 6.4, "FC3582": 9.6, "FC8482": 9.6, "HASSELBLAD L1D-20C": 13.2,
}


@dataclasses.dataclass(frozen=True)
class ExifPrior:
    """What EXIF says about one image: size (px), focal (px, with its source), GPS (deg, m)."""

    width: int
    height: int
    make: str | None
    model: str | None
    focal_mm: float | None
    focal_px: float | None
    focal_source: str  # "focal_plane_resolution" | "sensor_table" | "35mm_equivalent" | "none"
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None


def _clean(s):
    return s.replace("\x00", "").strip() if isinstance(s, str) else None


def _dms(v, ref) -> float | None:
    try:
        d, m, s = (float(x) for x in v)
    except (TypeError, ValueError):
        return None
    out = d + m / 60 + s / 3600
    return -out if ref in ("S", "W") else out


def read_exif_prior(path: str | os.PathLike) -> ExifPrior:
    """Read the EXIF prior of one JPEG (Pillow). Missing tags give None, never an error; a file
    that is not a readable image is a ValueError naming it."""
    from PIL import ExifTags, Image

    try:
        with Image.open(path) as im:
            width, height = im.size
            ex = im.getexif()
    except OSError as e:  # PIL.UnidentifiedImageError included
        raise ValueError(f"{path}: not a readable image ({type(e).__name__}); remove it from the "
                         f"folder or replace it.") from None
    tags = {ExifTags.TAGS.get(k, k): v for k, v in ex.items()}
    sub = {ExifTags.TAGS.get(k, k): v for k, v in ex.get_ifd(0x8769).items()}
    gps = {ExifTags.GPSTAGS.get(k, k): v for k, v in ex.get_ifd(0x8825).items()}
    make, model = _clean(tags.get("Make")), _clean(tags.get("Model"))
    f_mm = sub.get("FocalLength")
    f_mm = float(f_mm) if f_mm is not None and float(f_mm) > 0 else None
    f_px, source = None, "none"
    xres, unit = sub.get("FocalPlaneXResolution"), sub.get("FocalPlaneResolutionUnit")
    unit_mm = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}.get(int(unit) if unit else 0)
    if f_mm and xres and unit_mm and float(xres) > 0:
        f_px, source = f_mm * float(xres) / unit_mm, "focal_plane_resolution"
    elif f_mm and model and model.upper() in SENSOR_WIDTH_MM:
        f_px, source = f_mm / SENSOR_WIDTH_MM[model.upper()] * max(width, height), "sensor_table"
    elif sub.get("FocalLengthIn35mmFilm"):
        f35 = float(sub["FocalLengthIn35mmFilm"])
        if f35 > 0:
            f_px, source = f35 * math.hypot(width, height) / math.hypot(36.0, 24.0), "35mm_equivalent"
    lat = _dms(gps.get("GPSLatitude"), gps.get("GPSLatitudeRef"))
    lon = _dms(gps.get("GPSLongitude"), gps.get("GPSLongitudeRef"))
    alt = gps.get("GPSAltitude")
    alt = float(alt) * (-1 if gps.get("GPSAltitudeRef") in (b"\x01", 1) else 1) if alt is not None else None
    return ExifPrior(width, height, make, model, f_mm, f_px, source, lat, lon, alt)
