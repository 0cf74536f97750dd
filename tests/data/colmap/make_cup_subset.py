"""Make tests/data/colmap/cup: a 16-image subset of /work/shared/data/colmap_cup/sparse/0.

Greedy: start from the image with most triangulated points, add the image sharing most points
with the chosen set; keep points seen >= 2 times in the subset (their observations only, plus
the chosen images' full keypoint lists). Written with jaxcal.io.colmap.write_colmap (binary).
Run: /work/venv/bin/python tests/data/colmap/make_cup_subset.py
"""

import sys
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
from jaxcal.io.colmap import read_colmap, write_colmap  # noqa: E402

SRC = "/work/shared/data/colmap_cup/sparse/0"
N_IMAGES = 16


def main():
    p = read_colmap(SRC)
    sets = [set(p.obs_point[p.obs_image == i]) for i in range(p.num_images)]
    chosen = [int(np.argmax([len(s) for s in sets]))]
    while len(chosen) < N_IMAGES:
        have = set().union(*(sets[i] for i in chosen))
        rest = [i for i in range(p.num_images) if i not in chosen]
        chosen.append(max(rest, key=lambda i: len(sets[i] & have)))
    chosen = sorted(chosen)
    img_map = -np.ones(p.num_images, np.int64)
    img_map[chosen] = np.arange(len(chosen))
    keep_obs = img_map[p.obs_image] >= 0
    counts = np.bincount(p.obs_point[keep_obs], minlength=p.num_points)
    pts = np.flatnonzero(counts >= 2)
    pt_map = -np.ones(p.num_points, np.int64)
    pt_map[pts] = np.arange(len(pts))
    keep_obs &= pt_map[p.obs_point] >= 0
    cams = sorted(set(p.image_camera[chosen]))
    cam_map = {c: k for k, c in enumerate(cams)}
    m = p.meta["colmap"]
    meta = {"pixel_origin": "colmap", "colmap": {
        "camera_ids": m["camera_ids"][cams], "image_ids": m["image_ids"][chosen],
        "point3D_ids": m["point3D_ids"][pts], "colors": m["colors"][pts],
        "obs_point2D_idx": m["obs_point2D_idx"][keep_obs],
        "keypoints": tuple(m["keypoints"][i] for i in chosen)}}
    sub = p.replace(
        intrinsics=p.intrinsics[cams], image_camera=np.array([cam_map[c] for c in p.image_camera[chosen]]),
        quat_wxyz=p.quat_wxyz[chosen], translation=p.translation[chosen], points=p.points[pts],
        obs_pixels=p.obs_pixels[keep_obs], obs_image=img_map[p.obs_image[keep_obs]],
        obs_point=pt_map[p.obs_point[keep_obs]], image_names=tuple(p.image_names[i] for i in chosen),
        camera_sizes=p.camera_sizes[cams], meta=meta)
    out = Path(__file__).parent / "cup"
    write_colmap(sub, out, "bin", reference=None)
    print(f"{sub.num_images} images, {sub.num_points} points, {sub.num_observations} obs -> {out}")


if __name__ == "__main__":
    sys.exit(main())
