"""Project and unproject with jaxcal camera models, checked against OpenCV and COLMAP.

What it shows: `jaxcal.camera.img_from_cam` (camera-frame points -> pixels, with a validity
flag) and `cam_ray_from_img` (pixels -> unit rays), for a strongly distorted OPENCV lens
(k1 = -0.3 at a 90-degree diagonal field of view), a 180-degree Kannala-Brandt fisheye
(OPENCV_FISHEYE) and a Metashape frame camera; the pixel -> ray -> pixel round trip over the whole
image; the same numbers from cv2.projectPoints / cv2.fisheye.projectPoints and
pycolmap.Camera.img_from_cam; and the Jacobian d pixel / d params by autodiff.

Run:  python examples/01_project_and_unproject.py [--quick]
Prints one line per model: max round-trip error over the image grid (px), max difference to
OpenCV and to pycolmap (px), the widest ray angle reached (deg). Under 30 s on a laptop CPU.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def _grid(width, height, n):
    u, v = np.meshgrid(np.linspace(0, width, n), np.linspace(0, height, n))
    return np.stack([u.ravel(), v.ravel()], -1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="coarser image grid")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import cv2
    import pycolmap

    from jaxcal.camera import cam_ray_from_img, get_model, img_from_cam, img_from_cam_jacobians

    n = 9 if args.quick else 41
    t = np.pi / 2  # fisheye: the image circle (radius 320 px) is exactly 90 deg off-axis
    k_fe = np.array([0.03, -0.005, 0.001, -1e-4])
    f_fe = 320 / (t * (1 + k_fe @ t ** np.array([2, 4, 6, 8])))
    cameras = [
        ("OPENCV", np.array([572.0, 572.0, 320.0, 240.0, -0.3, 0.0, 0.0, 0.0]), (640, 480)),
        ("OPENCV_FISHEYE", np.r_[f_fe, f_fe, 320.0, 320.0, k_fe], (640, 640)),
        ("METASHAPE_FRAME", np.array([500.0, 3.5, -2.25, 0.4, -0.2, -0.15, 0.05, -0.01, 0.001,
                                      2e-4, -4e-4, 640.0, 480.0]), (640, 480)),
    ]
    print(f"{'model':16s} {'round trip px':>14s} {'vs cv2 px':>10s} {'vs pycolmap px':>15s} "
          f"{'max angle':>10s}")
    for name, params, (w, h) in cameras:
        pix = _grid(w, h, n)
        if name == "OPENCV_FISHEYE":
            pix = pix[np.hypot(pix[:, 0] - w / 2, pix[:, 1] - h / 2) <= w / 2]
        rays, valid = cam_ray_from_img(name, params, pix)
        uv, ok = img_from_cam(name, params, rays)
        rays, valid, uv = np.asarray(rays), np.asarray(valid) & np.asarray(ok), np.asarray(uv)
        round_trip = np.abs(uv - pix)[valid].max()
        angle = np.degrees(np.arccos(np.clip(rays[valid, 2], -1, 1))).max()
        # references on rays in front of the camera (cv2 and pycolmap stop at z > 0)
        front = rays[valid & (rays[:, 2] > 1e-6)]
        uv_front = np.asarray(img_from_cam(name, params, front)[0])
        cv_err = col_err = float("nan")
        if name in ("OPENCV", "OPENCV_FISHEYE"):
            K = np.array([[params[0], 0, params[2]], [0, params[1], params[3]], [0, 0, 1.0]])
            if name == "OPENCV":
                ref, _ = cv2.projectPoints(front, np.zeros(3), np.zeros(3), K, params[4:])
                ref = ref[:, 0]
            else:
                ref, _ = cv2.fisheye.projectPoints(front[None], np.zeros(3), np.zeros(3), K,
                                                   params[4:])
                ref = ref[0]
            cv_err = np.abs(uv_front - ref).max()
            cam = pycolmap.Camera(model=name, width=w, height=h, params=params)
            col_err = np.abs(uv_front - cam.img_from_cam(front)).max()
        def _e(v, width):
            return f"{'n/a':>{width}s}" if not np.isfinite(v) else f"{v:{width}.2e}"

        print(f"{name:16s} {round_trip:14.2e} {_e(cv_err, 10)} {_e(col_err, 15)} {angle:9.2f}°"
              f"  ({int(valid.sum())}/{len(pix)} pixels valid)")
    name, params, _ = cameras[0]
    J_params, J_point = img_from_cam_jacobians(name, params, np.array([0.3, -0.2, 1.0]))
    print(f"\nd pixel / d params for {name} {list(get_model(name).param_names)} at (0.3, -0.2, 1):")
    print(np.array2string(np.asarray(J_params), precision=4, suppress_small=True))
    _, behind = img_from_cam(name, params, np.array([0.1, 0.2, -1.0]))
    print(f"point behind the camera: valid = {bool(behind)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
