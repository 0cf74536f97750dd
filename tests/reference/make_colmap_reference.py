"""Write tests/reference/colmap_reference.json: pycolmap.Camera img_from_cam / cam_from_img /
cam_ray_from_img for every COLMAP model, at the typical parameters of tests/helpers.py.

Run from the repository root: ``python tests/reference/make_colmap_reference.py``. Pinned to
pycolmap 4.x: ``pycolmap.Camera(model=..., width=..., height=..., params=...)`` and the
array-valued img_from_cam (N, 3) -> (N, 2), cam_from_img (N, 2) -> (N, 2), cam_ray_from_img.
"""

from __future__ import annotations

import datetime
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.helpers import HEIGHT, WIDTH, points_in_view, typical_params  # noqa: E402

OUT = Path(__file__).with_name("colmap_reference.json")
WIDE = {"OPENCV_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "THIN_PRISM_FISHEYE",
        "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE", "EUCM", "SIMPLE_DIVISION",
        "DIVISION", "EQUIRECTANGULAR"}


def main() -> None:
    import pycolmap

    rng = np.random.default_rng(20261213)
    models = {}
    for name in pycolmap.CameraModelId.__members__:
        if name == "INVALID":
            continue
        params = typical_params(name)
        cam = pycolmap.Camera(model=name, width=WIDTH, height=HEIGHT, params=params)
        # In front of the camera (pycolmap's domain); 85 deg for wide models, 35 deg otherwise.
        pts = points_in_view(rng, 16, 85.0 if name in WIDE else 35.0)
        if name == "FOV":  # away from COLMAP's truncated series (r^2 < 1e-4): see fov.py
            pts = pts[np.hypot(pts[:, 0], pts[:, 1]) / pts[:, 2] > 0.02]
        pix = np.asarray(cam.img_from_cam(pts))
        models[name] = {
            "params_info": cam.params_info,
            "params": params.tolist(),
            "points_cam": pts.tolist(),
            "pixels": pix.tolist(),
            "cam_from_img": np.asarray(cam.cam_from_img(pix)).tolist(),
            "cam_ray_from_img": np.asarray(cam.cam_ray_from_img(pix)).tolist(),
        }
    doc = {
        "script": "tests/reference/make_colmap_reference.py",
        "library": f"pycolmap {pycolmap.__version__}",
        "date": datetime.date.today().isoformat(),
        "image_size": [WIDTH, HEIGHT],
        "models": models,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT} ({len(models)} models)")


if __name__ == "__main__":
    main()
