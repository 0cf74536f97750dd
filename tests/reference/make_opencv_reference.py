"""Write tests/reference/opencv_reference.json: cv2.projectPoints with 5, 8 and 14 distCoeffs,
cv2.fisheye.projectPoints, and the iterative inverses cv2.undistortPoints /
cv2.fisheye.undistortPoints (tight criteria), at the typical parameters of tests/helpers.py.

Run from the repository root: ``python tests/reference/make_opencv_reference.py``.
OpenCV's pixel origin (top-left pixel centre at (0, 0)) is what these numbers use; jaxcal's
models apply no shift, so the same parameters give the same pixels.
"""

from __future__ import annotations

import datetime
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.helpers import points_in_view, typical_params  # noqa: E402

OUT = Path(__file__).with_name("opencv_reference.json")
CRITERIA = (3, 200, 1e-16)  # cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS


def _k(p):
    return np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])


def main() -> None:
    import cv2

    rng = np.random.default_rng(20261214)
    cases = {}
    full14 = typical_params("OPENCV_FULL14")
    for label, model, n_coef in [("distcoeffs5", "OPENCV_FULL14", 5),
                                 ("distcoeffs8", "OPENCV_FULL14", 8),
                                 ("distcoeffs14", "OPENCV_FULL14", 14)]:
        dist = full14[4:4 + n_coef].copy()
        pts = points_in_view(rng, 16, 35.0)
        pix, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), _k(full14), dist)
        und = cv2.undistortPoints(pix.reshape(-1, 1, 2), _k(full14), dist, None, None, None,
                                  CRITERIA)
        cases[label] = {"K": _k(full14).tolist(), "dist": dist.tolist(), "points_cam": pts.tolist(),
                        "pixels": pix.reshape(-1, 2).tolist(),
                        "undistorted_xy": und.reshape(-1, 2).tolist()}
    fe = typical_params("OPENCV_FISHEYE")
    pts = points_in_view(rng, 16, 85.0)
    pix, _ = cv2.fisheye.projectPoints(pts[None], np.zeros(3), np.zeros(3), _k(fe), fe[4:])
    und = cv2.fisheye.undistortPoints(pix.reshape(-1, 1, 2), _k(fe), fe[4:], criteria=CRITERIA)
    cases["fisheye"] = {"K": _k(fe).tolist(), "dist": fe[4:].tolist(), "points_cam": pts.tolist(),
                        "pixels": pix.reshape(-1, 2).tolist(),
                        "undistorted_xy": und.reshape(-1, 2).tolist()}
    doc = {
        "script": "tests/reference/make_opencv_reference.py",
        "library": f"opencv {cv2.__version__}",
        "date": datetime.date.today().isoformat(),
        "criteria": list(CRITERIA),
        "cases": cases,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT} ({len(cases)} cases)")


if __name__ == "__main__":
    main()
