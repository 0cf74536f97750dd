"""OCamCalib's calib_results.txt (Scaramuzza's toolbox; read by its C/C++ `get_ocam_model`),
read into and written from jaxcal's OCAM model (jaxcal/camera/ocam.py).

The file, as the toolbox's `export_data` writes it: comment lines starting with '#' and, in
order, five data lines
  1. the direct polynomial (cam2world): its length, then a0 a1 ... (constant term first);
  2. the inverse polynomial (world2cam): its length, then its coefficients;
  3. the centre "row" and "column", starting from 0 (C convention): xc yc;
  4. the affine parameters c d e;
  5. the image size: height width.
The centre in this file is zero-based (the Matlab workspace's ocam_model is one-based).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._errors import FormatError


def _numbers(path, lineno, line, what):
    try:
        return [float(t) for t in line.split()]
    except ValueError:
        bad = next(t for t in line.split() if not _is_float(t))
        raise FormatError(path, lineno, f"expected numbers ({what})", bad) from None


def _is_float(t):
    try:
        float(t)
        return True
    except ValueError:
        return False


def read_ocamcalib(path: str | os.PathLike) -> dict:
    """{"params": OCAM params (OpenCV pixel origin), "width", "height", "invpol", "pol"} from a
    calib_results.txt. FormatError (file:line:token) on a malformed file; ValueError where the
    polynomial is not OCAM's (degree <= 4, a1 = 0, a0 < 0)."""
    from ..camera.ocam import from_ocamcalib

    path = Path(path)
    rows = [(i + 1, ln) for i, ln in enumerate(path.read_text().splitlines())
            if ln.strip() and not ln.lstrip().startswith("#")]
    what = ("direct polynomial: n a0 a1 ...", "inverse polynomial: n c0 c1 ...",
            "centre: row column", "affine: c d e", "image size: height width")
    if len(rows) < 5:
        raise FormatError(path, None, f"expected 5 data lines ({'; '.join(what)}), found "
                                      f"{len(rows)}")
    vals = [_numbers(path, n, ln, w) for (n, ln), w in zip(rows[:5], what, strict=True)]
    for k in (0, 1):
        n, line = rows[k]
        count = vals[k][0] if vals[k] else -1
        if count != len(vals[k]) - 1:
            raise FormatError(path, n, f"the count {count:g} does not match the "
                                       f"{len(vals[k]) - 1} coefficients that follow ({what[k]})",
                              line.split()[0] if line.split() else "")
    for k, want in ((2, 2), (3, 3), (4, 2)):
        if len(vals[k]) != want:
            n, line = rows[k]
            raise FormatError(path, n, f"expected {want} numbers ({what[k]})", line.strip())
    pol, invpol = vals[0][1:], vals[1][1:]
    xc, yc = vals[2]
    c, d, e = vals[3]
    height, width = (int(v) for v in vals[4])
    try:
        params = from_ocamcalib(pol, xc, yc, c, d, e, one_based=False)
    except ValueError as err:
        raise ValueError(f"{path}:{rows[0][0]}: {err}") from None
    return {"params": params, "width": width, "height": height, "invpol": invpol, "pol": pol}


def ocamcalib_text(params, width: int, height: int, max_radius_px: float | None = None,
                   degree: int = 12) -> str:
    """calib_results.txt content for OCAM `params` (OpenCV pixel origin): the exact direct
    polynomial and an inverse polynomial fitted over the image (to its farthest corner, or
    `max_radius_px`). The fit's worst radial error (px) is stated in a comment."""
    from ..camera.ocam import ocamcalib_invpol, to_ocamcalib

    o = to_ocamcalib(params, one_based=False)
    if max_radius_px is None:
        cx, cy = float(params[1]), float(params[2])
        max_radius_px = float(np.hypot(max(cx, width - cx), max(cy, height - cy)))
    invpol, err = ocamcalib_invpol(params, max_radius_px, degree=degree)
    g = lambda xs: " ".join(f"{x:.15e}" for x in xs)  # noqa: E731
    return (
        "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). "
        "These are used by cam2world\n\n"
        f"{len(o['pol'])} {g(o['pol'])}\n\n"
        "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). "
        "These are used by world2cam\n"
        f"#(written by jaxcal: fitted to rho <= {max_radius_px:.1f} px, max error {err:.2e} px)\n\n"
        f"{len(invpol)} {g(invpol)}\n\n"
        "#center: \"row\" and \"column\", starting from 0 (C convention)\n\n"
        f"{o['xc']:.15e} {o['yc']:.15e}\n\n"
        "#affine parameters \"c\", \"d\", \"e\"\n\n"
        f"{o['c']:.15e} {o['d']:.15e} {o['e']:.15e}\n\n"
        "#image size: \"height\" and \"width\"\n\n"
        f"{int(height)} {int(width)}\n\n")
