"""Checkerboard pre-calibration with jaxcal, checked against OpenCV on the same detections.

What it shows: the 13 OpenCV sample images (9x6 inner corners, 25 mm squares; shipped in
tests/data/opencv_chessboard) are detected (findChessboardCorners + cornerSubPix), initialised
by Zhang's closed form and per-view PnP, and refined by the jaxcal bundle adjuster with the
board corners as fixed points (`jaxcal.calib.calibrate_views`). The same detections go to
cv2.calibrateCameraExtended with CALIB_FIX_K3 (the same OPENCV model), and the two are
tabulated parameter by parameter with jaxcal's posterior sigma and OpenCV's std deviation.
`--synthetic` instead simulates a session of a known camera and prints truth, estimate and
the error in sigmas. The calibration (JSON, OpenCV/ROS YAML, COLMAP line, Metashape XML,
plots, report.md) is written to --out; calibration.json feeds
`jaxcal adjust --calibration calibration.json --calibration-mode fixed|prior`.

Run:  python examples/02_checkerboard_precalibration.py [--quick] [--synthetic] [--out DIR]
Prints the comparison table and the validation summary. Under 30 s on a laptop CPU
(compilation included); --quick skips the hold-out validation and the per-image drawings.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

IMAGES = Path(__file__).resolve().parents[1] / "tests" / "data" / "opencv_chessboard"
TRUE = np.array([540.0, 538.0, 330.0, 242.0, -0.28, 0.07, 0.0015, -0.0005])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="no hold-out validation, no image drawings")
    ap.add_argument("--synthetic", action="store_true", help="simulated session with known truth")
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    args = ap.parse_args(argv)

    from jaxcal.runtime.x64 import enable_x64_and_cache

    enable_x64_and_cache()
    import cv2

    from jaxcal.calib import Board, calibrate_views, detect_images
    from jaxcal.calib.outputs import write_outputs
    from jaxcal.calib.synthetic import simulate_session

    out = Path(args.out or tempfile.mkdtemp(prefix="jaxcal-02-"))
    out.mkdir(parents=True, exist_ok=True)
    board = Board("chessboard", 9, 6, 0.025)
    paths = sorted(IMAGES.glob("left*.jpg"))
    if args.synthetic:
        views = simulate_session("OPENCV", TRUE, 640, 480, board, num_views=13, noise_px=0.3, seed=7)
        paths = None
    else:
        views = detect_images(paths, board, log=print)
    res = calibrate_views(views, 640, 480, model="OPENCV", board=board, holdout=0 if args.quick else 3)
    write_outputs(res, out, views if paths else None, paths, images=not args.quick)

    obj = [board.object_points()[v.point_ids].astype(np.float32) for v in views if v.found]
    img = [v.pixels.astype(np.float32).reshape(-1, 1, 2) for v in views if v.found]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    rms, K, dist, _, _, sd, _, _ = cv2.calibrateCameraExtended(obj, img, (640, 480), None, None,
                                                               flags=cv2.CALIB_FIX_K3, criteria=crit)
    cv = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *dist.ravel()[:4]])
    print(f"\n{'param':6s} {'jaxcal':>14s} {'sigma':>10s} {'cv2':>14s} {'cv2 std':>10s} {'diff/sigma':>10s}"
          + (f" {'truth':>10s} {'err/sigma':>9s}" if args.synthetic else ""))
    for i, name in enumerate(res.param_names):
        line = (f"{name:6s} {res.params[i]:14.8g} {res.sigma[i]:10.3g} {cv[i]:14.8g} {sd.ravel()[i]:10.3g} "
                f"{(res.params[i] - cv[i]) / res.sigma[i]:10.2e}")
        if args.synthetic:
            line += f" {TRUE[i]:10.5g} {(res.params[i] - TRUE[i]) / res.sigma[i]:9.2f}"
        print(line)
    print(f"RMS (sqrt(sum |r|^2 / n_points)): jaxcal {res.rms_px:.5f} px, cv2 {rms:.5f} px; "
          f"engine {res.engine}, {res.iterations} iterations")
    val = res.validation
    if "holdout" in val:
        h = val["holdout"]
        print(f"3-fold hold-out: train {h['train_rms_px']:.4f} px, test {h['test_rms_px']:.4f} px "
              f"(ratio {h['ratio']:.2f})")
    s = val["straightness"]
    print(f"line straightness: raw {s['raw_rms_px']:.3f} px -> undistorted {s['undistorted_rms_px']:.3f} px")
    for w in res.warnings:
        print("warning:", w)
    print(f"wrote {out}/calibration.json and the other outputs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
