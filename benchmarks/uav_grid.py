"""A deterministic UAV grid block as a BAL problem (numpy only: solver subprocesses need no JAX).

The product's own use case at scale (issue 10, "Speed and memory"): nadir images flown in
serpentine strips over gently rolling terrain. Defaults (`make_uav_grid()`):

* 25 strips x 40 images = 1000 images; strips run along world +x / -x alternately (image 0
  is the first exposure of strip 0, images are numbered in flight order), strips step in +y.
* A 4000 x 3000 px frame camera, f = 3000 px (long side across the track), 100 m above the
  datum: ground footprint ~133 m across x ~100 m along the track (GSD ~3.3 cm).
* 80 % forward overlap (base 20 m), 60 % side overlap (strip spacing ~53 m): an interior
  ground point is inside 1 / ((1 - 0.8) (1 - 0.6)) = 12.5 images, the block's mean over its
  ground points is ~12 (fewer near the block edges); see `expected_images_per_point`.
* 75 ground points per image (75k) drawn uniformly over the rectangle spanned by the
  nominal exposure centres, on a smooth terrain (+-4 m) plus 0-2 m of clutter; each point
  is observed in every image whose frame it falls in (10 px margin, in front, |p| bounded),
  ~12 per point, ~0.92M observations. Every point is seen by >= 2 images.

BAL / Snavely conventions as benchmarks/synthetic_bal.py and jaxcal/io/bal.py: cameras
(n_cam, 9) = angle-axis r, t, f, k1, k2 of cam_from_world (P = R(r) X + t); the camera looks
down -z (a nadir camera's z axis points up), pixel = f (1 + k1 |p|^2 + k2 |p|^4) p with
p = -P[:2] / P_z, origin at the image centre, y up. Intrinsics are per camera (as in every
BAL file): a common lens (f 3000 px, k1 -0.05, k2 0.01) with small per-image differences.

Truth: flight-plan poses with GNSS-like position jitter (0.5 m horizontal, 0.3 m vertical)
and 1.5 deg roll/pitch, 2 deg crab. Observations: true projections + N(0, noise_px) per
coordinate (default 0.7 px). Start: what an SfM run on such a block hands the adjuster, the
whole block (points, centres, and attitudes following the surface) bent into a dome whose sag
is 1.5 % of the block's half-diagonal (the classic nadir-block failure of a wrong k1), f 2 %
and k1 0.02 too large in every image, then independent noise (rotation 1 mrad, centre 5 cm,
f 0.5 %, k1 0.005, k2 0.002, points 5 cm): initial RMS ~40 px. Undoing the smooth dome is a
weak, curved mode: Ceres's LM (ftol 1e-6) takes 18 iterations on 5 x 20 images, 29 on 10 x 40;
independent noise alone, however large, is undone in 6-10.

Observations are ordered by (camera, point), points by the first image that sees them.
"""

from __future__ import annotations

import numpy as np

from .synthetic_bal import rodrigues_rotate, snavely_project

DEFAULTS = dict(
    forward_overlap=0.8, side_overlap=0.6,
    width_px=4000, height_px=3000, focal_px=3000.0, k1=-0.05, k2=0.01, flying_height_m=100.0,
    points_per_image=75, terrain_amplitude_m=4.0, clutter_m=2.0, margin_px=10.0, noise_px=0.7,
    # cross strips flown after the block along +y / -y, evenly spaced over its length, each
    # covering its width at the block's base (0: none; at the block's own strip spacing, the
    # pair of perpendicular grids is a double grid)
    cross_strips=0,
    # start: dome sag / block half-diagonal, common f (relative) and k1 biases, then sigmas of
    # rotation (rad), centre (m), f (relative), k1, k2, points (m)
    start_dome=0.015, start_focal_bias=0.02, start_k1_bias=0.02,
    start_rotation=1e-3, start_centre_m=0.05, start_focal=0.005, start_k1=0.005, start_k2=0.002,
    start_point_m=0.05,
)
# named block shapes beside the default grid: name -> (full size, small size or None), each
# (strips, images per strip, forward overlap, side overlap[, other `make_uav_grid` settings]);
# benchmarks/uav_shapes.py times the linear-solver paths on them, benchmarks/bal.py runs the
# full sizes against Ceres as uav-<name>
_SQUARE_FRAME = {"width_px": 3000, "height_px": 3000}  # square footprints, 100 m a side
SHAPES = {
    "square-80-60": ((32, 32, 0.8, 0.6), (12, 12, 0.8, 0.6)),
    "square-70-70": ((32, 32, 0.7, 0.7), (12, 12, 0.7, 0.7)),
    "rect-80-60": ((15, 70, 0.8, 0.6), (6, 30, 0.8, 0.6)),
    "rect-60-60": ((15, 70, 0.6, 0.6), (6, 30, 0.6, 0.6)),
    "corridor-80-60": ((2, 300, 0.8, 0.6), (2, 100, 0.8, 0.6)),
    "square-footprint-80-60": ((25, 40, 0.8, 0.6, _SQUARE_FRAME), (10, 16, 0.8, 0.6, _SQUARE_FRAME)),
    # cross strips at about the block's strip spacing: two perpendicular grids
    "double-grid-80-60": ((16, 32, 0.8, 0.6, {"cross_strips": 12}),
                          (7, 14, 0.8, 0.6, {"cross_strips": 6})),
    # a grid with a few cross strips (the calibration flight's usual addition)
    "grid-cross-80-60": ((22, 40, 0.8, 0.6, {"cross_strips": 3}),
                         (8, 20, 0.8, 0.6, {"cross_strips": 2})),
    "grid-3000": ((50, 60, 0.8, 0.6), None),
}


def make_shape(spec, *, seed: int = 0, **kwargs) -> dict:
    """`make_uav_grid` of a `SHAPES` spec (strips, images per strip, forward overlap, side
    overlap[, settings]); kwargs override the spec's settings."""
    strips, per_strip, fwd, side, *extra = spec
    settings = {**(extra[0] if extra else {}), **kwargs}
    return make_uav_grid(strips, per_strip, seed=seed, forward_overlap=fwd, side_overlap=side,
                         **settings)


_MAX_R2 = 1.0  # undistorted |p|^2 bound: inside the lens's monotone range (k1, k2 as above)


def _rotation_matrix_to_angle_axis(R: np.ndarray) -> np.ndarray:
    """Angle-axis rows (n, 3) of rotation matrices (n, 3, 3), for angles < pi (as here)."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    th = np.arccos(cos)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = np.sin(th)
    scale = np.where(s > 1e-12, th / (2 * np.where(s > 1e-12, s, 1.0)), 0.5)
    return w * scale[:, None]


def _rot(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about a coordinate axis."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((len(angle), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[:, axis, axis] = 1.0
    R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j] = c, -s, s, c
    return R


def block_geometry(num_strips: int = 25, images_per_strip: int = 40, *, forward_overlap: float = 0.8,
                   side_overlap: float = 0.6, width_px: int = 4000, height_px: int = 3000,
                   focal_px: float = 3000.0, flying_height_m: float = 100.0, **_) -> dict:
    """The flight plan's nominal numbers (flat ground at the datum, pinhole footprint)."""
    across = width_px / focal_px * flying_height_m   # footprint across the track (image x)
    along = height_px / focal_px * flying_height_m   # footprint along the track (image y)
    base = (1 - forward_overlap) * along
    spacing = (1 - side_overlap) * across
    return {"footprint_across_m": across, "footprint_along_m": along, "base_m": base,
            "strip_spacing_m": spacing, "block_length_m": (images_per_strip - 1) * base,
            "block_width_m": (num_strips - 1) * spacing, "gsd_m": flying_height_m / focal_px,
            "interior_images_per_point": 1 / ((1 - forward_overlap) * (1 - side_overlap))}


def _coverage_1d(n: int, step: float, footprint: float) -> float:
    """Mean number of footprints [c - footprint/2, c + footprint/2], c = 0, step, ..., (n-1) step,
    covering a point uniform on [0, (n - 1) step]."""
    length = (n - 1) * step
    c = np.arange(n) * step
    inside = np.clip(np.minimum(c + footprint / 2, length) - np.maximum(c - footprint / 2, 0.0), 0.0, None)
    return float(inside.sum() / length)


def expected_images_per_point(num_strips: int = 25, images_per_strip: int = 40, *, clearance_m=None,
                              k1: float = DEFAULTS["k1"], k2: float = DEFAULTS["k2"], margin_px: float = 0.0,
                              **kwargs) -> float:
    """Mean images per ground point predicted from the block's geometry.

    Flat ground `clearance_m` below the cameras (default: the flying height), nadir images,
    footprints grown by the lens's barrel distortion (the ground at the frame's edge midpoints)
    and shrunk by `margin_px`, points uniform over the rectangle of exposure centres: the
    along- and across-track coverages are independent, so the mean is their product.
    """
    p = {**DEFAULTS, **kwargs}
    h = p["flying_height_m"] if clearance_m is None else clearance_m
    g = block_geometry(num_strips, images_per_strip, **p)
    f = p["focal_px"]

    def undistort(rd):  # Newton on r (1 + k1 r^2 + k2 r^4) = rd
        r = rd
        for _ in range(20):
            r -= (r * (1 + k1 * r**2 + k2 * r**4) - rd) / (1 + 3 * k1 * r**2 + 5 * k2 * r**4)
        return r

    across = 2 * undistort((p["width_px"] / 2 - margin_px) / f) * h
    along = 2 * undistort((p["height_px"] / 2 - margin_px) / f) * h
    return (_coverage_1d(images_per_strip, g["base_m"], along)
            * _coverage_1d(num_strips, g["strip_spacing_m"], across))


def terrain_height(x: np.ndarray, y: np.ndarray, amplitude_m: float = 4.0) -> np.ndarray:
    """Smooth rolling terrain (m above the datum), |z| <= amplitude_m, mean ~0 over a block."""
    return amplitude_m * (0.5 * np.sin(2 * np.pi * x / 420.0 + 0.3) * np.cos(2 * np.pi * y / 610.0)
                          + 0.3 * np.sin(2 * np.pi * (x + y) / 170.0) + 0.2 * np.cos(2 * np.pi * (x - 2 * y) / 95.0))


def make_uav_grid(num_strips: int = 25, images_per_strip: int = 40, *, seed: int = 0, **kwargs) -> dict:
    """A UAV grid block as a BAL problem with a perturbed start.

    Args:
        num_strips, images_per_strip: block size (images = num_strips * images_per_strip, plus
            the cross strips' images where `cross_strips` is set).
        seed: the only source of randomness (the result is a function of the arguments).
        **kwargs: overrides of `DEFAULTS` (overlaps, camera, flying height, point density,
            noise_px = per-coordinate pixel noise sigma, ...).

    Returns:
        dict with the BAL arrays of the start (cameras, points, camera_index, point_index,
        pixels), the truth (true_cameras, true_points), image_size (width, height) px and
        params (the generator's settings and block_geometry numbers).
    """
    unknown = set(kwargs) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"make_uav_grid: unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    if num_strips < 2 or images_per_strip < 2:
        raise ValueError(f"make_uav_grid needs >= 2 strips of >= 2 images, got {num_strips} x {images_per_strip}.")
    p = {**DEFAULTS, **kwargs}
    g = block_geometry(num_strips, images_per_strip, **p)
    rng = np.random.default_rng(seed)

    # ---- flight plan: serpentine strips along x, stepping in y; image numbers in flight order
    xs, ys, heading0 = _strips(num_strips, images_per_strip, g["base_m"], g["strip_spacing_m"])
    if p["cross_strips"]:
        per_cross = int(np.floor(g["block_width_m"] / g["base_m"] + 1e-9)) + 1
        step = g["block_length_m"] / max(p["cross_strips"] - 1, 1)
        cy, cx, ch = _strips(p["cross_strips"], per_cross, g["base_m"], step)
        xs, ys = np.concatenate([xs, cx]), np.concatenate([ys, cy])
        # heading h points the camera's forward axis along (cos h, -sin h): -90 deg is +y
        heading0 = np.concatenate([heading0, ch - np.pi / 2])
    n_cam = len(xs)
    centres = np.stack([xs, ys, np.full(n_cam, p["flying_height_m"])], axis=1)
    centres += rng.normal(0, [0.5, 0.5, 0.3], (n_cam, 3))
    # camera axes in the world for heading +x: x_cam = -y (right of the track), y_cam = +x
    # (forward), z_cam = +z (up: BAL cameras look down -z); heading -x turns it 180 deg about z.
    base = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    heading = heading0 + rng.normal(0, np.deg2rad(2.0), n_cam)  # crab
    roll, pitch = (rng.normal(0, np.deg2rad(1.5), n_cam) for _ in range(2))
    # cam_from_world = attitude noise (camera frame) @ heading @ base
    R = _rot(1, roll) @ _rot(0, pitch) @ _rot(2, heading) @ base
    rot = _rotation_matrix_to_angle_axis(R)
    trans = -np.einsum("nij,nj->ni", R, centres)
    intr = np.stack([p["focal_px"] * (1 + rng.normal(0, 0.002, n_cam)), p["k1"] + rng.normal(0, 0.002, n_cam),
                     p["k2"] + rng.normal(0, 0.0005, n_cam)], axis=1)
    cameras = np.concatenate([rot, trans, intr], axis=1)

    # ---- ground points: uniform over the exposure-centre rectangle, on terrain + clutter
    n_pt = p["points_per_image"] * n_cam
    px_, py_ = rng.uniform(0, g["block_length_m"], n_pt), rng.uniform(0, g["block_width_m"], n_pt)
    pz_ = terrain_height(px_, py_, p["terrain_amplitude_m"]) + rng.uniform(0, p["clutter_m"], n_pt)
    points = np.stack([px_, py_, pz_], axis=1)

    # ---- visibility: candidate images by footprint (a generous box), then the exact test
    half_w, half_h = p["width_px"] / 2 - p["margin_px"], p["height_px"] / 2 - p["margin_px"]
    reach = 0.65 * max(g["footprint_across_m"], g["footprint_along_m"]) + 5 * g["gsd_m"] * p["margin_px"]
    order = np.argsort(points[:, 0], kind="stable")
    sx = points[order, 0]
    ci_list, pi_list = [], []
    for i in range(n_cam):
        lo, hi = np.searchsorted(sx, [centres[i, 0] - reach, centres[i, 0] + reach])
        cand = order[lo:hi]
        cand = cand[np.abs(points[cand, 1] - centres[i, 1]) < reach]
        P = points[cand] @ R[i].T + trans[i]
        front = P[:, 2] < -1.0
        pp = -P[:, :2] / np.where(front, P[:, 2], -1.0)[:, None]
        r2 = np.sum(pp * pp, axis=1)
        uv = pp * (intr[i, 0] * (1 + intr[i, 1] * r2 + intr[i, 2] * r2 * r2))[:, None]
        ok = front & (r2 < _MAX_R2) & (np.abs(uv[:, 0]) <= half_w) & (np.abs(uv[:, 1]) <= half_h)
        ci_list.append(np.full(int(ok.sum()), i))
        pi_list.append(cand[ok])
    camera_index = np.concatenate(ci_list)
    point_index = np.concatenate(pi_list)

    # points seen by < 2 images are no tie points: drop them; renumber by first image (SfM-like)
    count = np.bincount(point_index, minlength=n_pt)
    first = np.full(n_pt, n_cam)
    np.minimum.at(first, point_index, camera_index)
    keep = np.flatnonzero(count >= 2)
    keep = keep[np.lexsort((keep, first[keep]))]
    new_id = np.full(n_pt, -1)
    new_id[keep] = np.arange(len(keep))
    sel = new_id[point_index] >= 0
    camera_index, point_index = camera_index[sel], new_id[point_index[sel]]
    points = points[keep]
    sort = np.lexsort((point_index, camera_index))
    camera_index, point_index = camera_index[sort], point_index[sort]

    pixels = snavely_project(cameras, points, camera_index, point_index)
    pixels = pixels + rng.normal(0, p["noise_px"], pixels.shape)

    # ---- start: an SfM-like start, the block bent into a dome (the classic failure of a nadir
    # block with a wrong k1), biased intrinsics, then independent noise on every parameter
    true_centres = -np.einsum("nji,nj->ni", R, trans)
    centre = np.array([g["block_length_m"], g["block_width_m"]]) / 2
    half_diag = float(np.hypot(g["block_length_m"], g["block_width_m"]) / 2)
    kappa = 2 * p["start_dome"] / half_diag  # height -kappa/2 |d|^2: sag start_dome * half_diag

    def dome(X):
        dx = X[:, :2] - centre
        return X - np.outer(0.5 * kappa * np.sum(dx * dx, axis=1), [0.0, 0.0, 1.0]), -kappa * dx

    start_centres, slope = dome(true_centres)
    # cameras tilt with the bent surface: world rotation taking up to its normal (-s_x, -s_y, 1)
    tilt = _rot(1, -np.arctan(slope[:, 0])) @ _rot(0, np.arctan(slope[:, 1]))
    start = cameras.copy()
    start[:, 0:3] = (_rotation_matrix_to_angle_axis(R @ np.transpose(tilt, (0, 2, 1)))
                     + rng.normal(0, p["start_rotation"], (n_cam, 3)))
    start[:, 3:6] = -rodrigues_rotate(start[:, 0:3], start_centres + rng.normal(0, p["start_centre_m"], (n_cam, 3)))
    start[:, 6] *= 1 + p["start_focal_bias"] + rng.normal(0, p["start_focal"], n_cam)
    start[:, 7] += p["start_k1_bias"] + rng.normal(0, p["start_k1"], n_cam)
    start[:, 8] += rng.normal(0, p["start_k2"], n_cam)
    start_pts = dome(points)[0] + rng.normal(0, p["start_point_m"], points.shape)
    return {"cameras": start, "points": start_pts, "camera_index": camera_index.astype(np.int64),
            "point_index": point_index.astype(np.int64), "pixels": pixels,
            "true_cameras": cameras, "true_points": points,
            "image_size": np.array([p["width_px"], p["height_px"]]),
            "params": {"num_strips": num_strips, "images_per_strip": images_per_strip, "seed": seed, **p, **g}}


def _strips(n_strips: int, per_strip: int, base_m: float, spacing_m: float):
    """Serpentine strips along x stepping in y: (x (n,) m, y (n,) m, heading (n,) rad) of each
    exposure in flight order, heading 0 along +x and pi along -x."""
    strip = np.repeat(np.arange(n_strips), per_strip)
    k = np.tile(np.arange(per_strip), n_strips)
    forward = strip % 2 == 0
    xs = np.where(forward, k, per_strip - 1 - k) * base_m
    return xs, strip * spacing_m, np.where(forward, 0.0, np.pi)


def images_per_point(problem: dict) -> np.ndarray:
    """Track length (images observing it) of every point."""
    return np.bincount(problem["point_index"], minlength=len(problem["points"]))
