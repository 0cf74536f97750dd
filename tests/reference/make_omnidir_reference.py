"""Golden values for the MEI model from OpenCV's omnidir module (cv2.omnidir).

cv2.omnidir ships only in opencv-contrib-python(-headless), which installs into the same `cv2`
package as the opencv-python-headless that jaxcal depends on (both at once break cv2), so this
script runs in a venv of its own and the tests read the JSON it writes:

    python3 -m venv /tmp/omni && /tmp/omni/bin/pip install opencv-contrib-python-headless numpy
    /tmp/omni/bin/python tests/reference/make_omnidir_reference.py [CORNERS_XML]

CORNERS_XML defaults to ../shared/data/opencv_omnidir_corners/omni_calib_data.xml (OpenCV's
omnidir tutorial corners; the JSON keeps its sha256). Writes tests/reference/omnidir_reference.json:

* "projections": cv2.omnidir.projectPoints (rvec = tvec = 0, so the points are camera-frame
  points) of a grid of directions and depths, for parameter sets xi in {0.3, 1, 1.8, 3} with
  distortion, skew 0 (MEI has none); only directions inside each model's domain.
* "calibration": cv2.omnidir.calibrate on the corners with CALIB_FIX_SKEW (MEI has no skew),
  run to convergence (criteria COUNT + EPS, 100000 iterations, eps 1e-15: the solver is a damped
  Gauss-Newton whose step is scaled by 1 - 0.99^(iter + 1), so the usual 200 iterations / 1e-8 stop
  far from the minimum); also the result with the usual criteria and the one with the skew
  free, for the record. rms is OpenCV's: sqrt(sum |r|^2 / n_points).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_XML = HERE.parents[2] / "shared" / "data" / "opencv_omnidir_corners" / "omni_calib_data.xml"

PARAM_SETS = [  # xi, fx, fy, cx, cy, k1, k2, p1, p2
    [0.3, 420.0, 415.0, 640.5, 480.25, -0.12, 0.02, 1e-3, -5e-4],
    [1.0, 700.0, 705.0, 635.0, 482.0, -0.25, 0.06, 4e-4, 8e-4],
    [1.8, 1100.0, 1095.0, 644.0, 476.0, -0.4, 0.15, -6e-4, 3e-4],
    [3.0, 1700.0, 1710.0, 630.0, 490.0, 0.05, -0.01, 2e-4, -2e-4],
]


def _directions(xi: float) -> np.ndarray:
    """Unit directions from the axis out to just inside the domain (z_s > -w) or to where the
    undistorted image radius |m| reaches 2 (pixels of a real image), 12 azimuths."""
    w = xi if xi <= 1 else 1.0 / xi
    t = np.radians(np.linspace(0.0, 179.0, 3581))
    m = np.sin(t) / np.maximum(np.cos(t) + xi, 1e-12)
    inside = (np.cos(t) > -w) & (m <= 2.0)
    max_theta = min(np.degrees(t[inside].max()), np.degrees(np.arccos(-w)) - 5.0, 120.0)
    theta = np.radians(np.linspace(0.0, max_theta, 9))
    phi = np.radians(np.arange(0, 360, 30) + 7.0)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)


def projections() -> list[dict]:
    out = []
    for ps in PARAM_SETS:
        xi, fx, fy, cx, cy = ps[:5]
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        D = np.array(ps[5:], np.float64).reshape(1, 4)
        dirs = _directions(xi)
        pts = np.concatenate([d * dirs for d in (0.5, 2.0, 7.0)])
        uv, _ = cv2.omnidir.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, xi, D)
        out.append({"params": ps, "points_cam": pts.tolist(), "pixels": uv.reshape(-1, 2).tolist()})
    return out


def read_corners(path: Path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    obj_node, img_node, size_node = (fs.getNode(k) for k in ("objectPoints", "imagePoints", "imageSize"))
    obj = [obj_node.at(i).mat().reshape(-1, 1, 3).astype(np.float64) for i in range(obj_node.size())]
    img = [img_node.at(i).mat().reshape(-1, 1, 2).astype(np.float64) for i in range(img_node.size())]
    size = (int(size_node.at(0).real()), int(size_node.at(1).real()))
    fs.release()
    return obj, img, size


def _calibrate(obj, img, size, flags, max_count, eps):
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, max_count, eps)
    rms, K, xi, D, rvecs, tvecs, idx = cv2.omnidir.calibrate(obj, img, size, None, None, None, flags,
                                                            crit)
    return {"flags": int(flags), "criteria": [int(max_count), float(eps)], "rms_px": float(rms),
            "xi": float(np.asarray(xi).ravel()[0]), "K": np.asarray(K).tolist(),
            "D": np.asarray(D).ravel().tolist(), "views_used": np.asarray(idx).ravel().tolist(),
            "rvecs": [np.asarray(r).ravel().tolist() for r in rvecs],
            "tvecs": [np.asarray(t).ravel().tolist() for t in tvecs]}


def calibration(path: Path) -> dict:
    obj, img, size = read_corners(path)
    fix_skew = cv2.omnidir.CALIB_FIX_SKEW
    converged = _calibrate(obj, img, size, fix_skew, 100000, 1e-15)
    # a second, longer run shows the first one had reached its minimum
    longer = _calibrate(obj, img, size, fix_skew, 200000, 1e-16)
    converged["change_vs_longer_run"] = {
        "xi": abs(longer["xi"] - converged["xi"]), "rms_px": abs(longer["rms_px"] - converged["rms_px"]),
        "fx": abs(longer["K"][0][0] - converged["K"][0][0])}
    return {
        "corners": {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                    "num_views": len(obj), "points_per_view": int(obj[0].shape[0]),
                    "image_size": list(size)},
        "converged_fix_skew": converged,
        "usual_criteria_fix_skew": _calibrate(obj, img, size, fix_skew, 200, 1e-8),
        "converged_free_skew": _calibrate(obj, img, size, 0, 100000, 1e-15),
    }


def main(argv: list[str]) -> int:
    path = Path(argv[1]) if len(argv) > 1 else DEFAULT_XML
    ref = {"opencv_version": cv2.__version__, "model": "MEI (xi, fx, fy, cx, cy, k1, k2, p1, p2)",
           "projections": projections(), "calibration": calibration(path)}
    out = HERE / "omnidir_reference.json"
    out.write_text(json.dumps(ref, indent=1) + "\n")
    c = ref["calibration"]
    for k in ("converged_fix_skew", "usual_criteria_fix_skew", "converged_free_skew"):
        r = c[k]
        print(f"{k}: xi {r['xi']:.8g} fx {r['K'][0][0]:.8g} fy {r['K'][1][1]:.8g} "
              f"rms {r['rms_px']:.8g} px, views {len(r['views_used'])}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
