"""Deterministic synthetic BAL-like problems (numpy only: solver subprocesses need no JAX).

A street-like strip: cameras every 1 m along x at ~10 m height, looking down (-z, the BAL
convention) with small random tilts; per-camera Snavely intrinsics f ~ 500 px, k1, k2 small.
Points fill the strip below (|y| < 3 m, |z| < 2 m); each is seen by 3-4 cameras among the 9
nearest, so tracks, camera-point graph and Schur structure resemble Ladybug. Observations are
the true projections plus Gaussian noise; the start perturbs points, poses and intrinsics so
the initial RMS is a few px (Ladybug's "pre" start is ~5 px).

Arrays follow the BAL file: cameras (n_cam, 9) = angle-axis r, t, f, k1, k2 (cam_from_world,
P = R(r) X + t), points (n_pt, 3), camera_index / point_index (n_obs,), pixels (n_obs, 2).

`permute_bal` relabels a problem at random (the "unordered-<n>" benchmark problems): the same
collection with no locality left in its camera, point or observation order.
"""

from __future__ import annotations

import numpy as np

SIZES = {
    # name: (cameras, points, observations)
    "synthetic-50": (50, 10_000, 30_000),
    "synthetic-250": (250, 100_000, 300_000),
    "synthetic-1000": (1000, 400_000, 1_500_000),
}
_WINDOW = 9  # candidate cameras per point


def rodrigues_rotate(r: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R(r) x for angle-axis rows r (n, 3) and points x (n, 3), Rodrigues' formula (numpy)."""
    th = np.linalg.norm(r, axis=1, keepdims=True)
    small = th < 1e-12
    k = r / np.where(small, 1.0, th)
    c, s = np.cos(th), np.sin(th)
    out = x * c + np.cross(k, x) * s + k * np.sum(k * x, axis=1, keepdims=True) * (1 - c)
    return np.where(small, x + np.cross(r, x), out)


def snavely_project(cameras: np.ndarray, points: np.ndarray, camera_index, point_index) -> np.ndarray:
    """BAL pixels (n_obs, 2): P = R X + t, p = -P[:2]/P_z, pixel = f (1 + k1 |p|^2 + k2 |p|^4) p."""
    cam = cameras[camera_index]
    p_cam = rodrigues_rotate(cam[:, :3], points[point_index]) + cam[:, 3:6]
    p = -p_cam[:, :2] / p_cam[:, 2:3]
    r2 = np.sum(p * p, axis=1)
    scale = cam[:, 6] * (1 + cam[:, 7] * r2 + cam[:, 8] * r2 * r2)
    return p * scale[:, None]


def bal_cost(cameras, points, camera_index, point_index, pixels) -> float:
    """0.5 * sum of squared reprojection residuals (px^2), the Ceres/BAL cost."""
    r = snavely_project(cameras, points, camera_index, point_index) - pixels
    return 0.5 * float(np.sum(r * r))


def make_synthetic_bal(num_cameras: int, num_points: int, num_observations: int, *, seed: int = 0,
                       noise_px: float = 0.5) -> dict:
    """A synthetic BAL problem with a perturbed start.

    Returns a dict with the BAL arrays of the *start* (cameras, points, camera_index,
    point_index, pixels) and the truth (true_cameras, true_points).
    """
    if num_cameras < _WINDOW:
        raise ValueError(f"make_synthetic_bal needs num_cameras >= {_WINDOW}, got {num_cameras}.")
    if not 2 * num_points <= num_observations <= _WINDOW * num_points:
        raise ValueError(f"make_synthetic_bal: num_observations must be 2..{_WINDOW} per point, "
                         f"got {num_observations} for {num_points} points.")
    rng = np.random.default_rng(seed)
    n_cam, n_pt = num_cameras, num_points

    centres = np.stack([np.arange(n_cam, dtype=np.float64), rng.normal(0, 0.3, n_cam),
                        10.0 + rng.normal(0, 0.5, n_cam)], axis=1)
    rot = rng.normal(0, 0.05, (n_cam, 3))
    trans = -rodrigues_rotate(rot, centres)
    intr = np.stack([500.0 + rng.normal(0, 20, n_cam), rng.normal(0, 0.02, n_cam),
                     rng.normal(0, 0.005, n_cam)], axis=1)
    cameras = np.concatenate([rot, trans, intr], axis=1)
    points = np.stack([rng.uniform(-0.5, n_cam - 0.5, n_pt), rng.uniform(-3, 3, n_pt),
                       rng.uniform(-2, 2, n_pt)], axis=1)

    # track lengths summing to num_observations, cameras drawn from the 9 nearest
    base, extra = divmod(num_observations, n_pt)
    length = np.full(n_pt, base)
    length[rng.permutation(n_pt)[:extra]] += 1
    first = np.clip(np.rint(points[:, 0]).astype(np.int64) - _WINDOW // 2, 0, n_cam - _WINDOW)
    order = np.argsort(rng.random((n_pt, _WINDOW)), axis=1)
    take = np.arange(_WINDOW)[None, :] < length[:, None]
    point_index = np.repeat(np.arange(n_pt), length)
    camera_index = (first[:, None] + order)[take]
    sort = np.lexsort((camera_index, point_index))
    camera_index, point_index = camera_index[sort], point_index[sort]

    pixels = snavely_project(cameras, points, camera_index, point_index)
    pixels = pixels + rng.normal(0, noise_px, pixels.shape)

    start_cams = cameras.copy()
    # perturb rotation and centre (not t, which would move far cameras' centres by |C| * angle)
    start_cams[:, 0:3] += rng.normal(0, 1e-3, (n_cam, 3))
    start_cams[:, 3:6] = -rodrigues_rotate(start_cams[:, 0:3], centres + rng.normal(0, 0.01, (n_cam, 3)))
    start_cams[:, 6] *= 1 + rng.normal(0, 0.005, n_cam)
    start_cams[:, 7] += rng.normal(0, 0.002, n_cam)
    start_pts = points + rng.normal(0, 0.01, points.shape)
    return {"cameras": start_cams, "points": start_pts, "camera_index": camera_index,
            "point_index": point_index, "pixels": pixels, "true_cameras": cameras, "true_points": points}


def make_named(name: str, seed: int = 0) -> dict:
    """One of SIZES by name (e.g. "synthetic-50")."""
    return make_synthetic_bal(*SIZES[name], seed=seed)


def permute_bal(problem: dict, *, seed: int = 0) -> dict:
    """The same problem under random labels: an unordered collection.

    Cameras and points are renumbered by random permutations (true_cameras / true_points
    follow when present) and the observations are re-sorted by the new (camera, point)
    indices, as a BAL file written from the relabelled collection would be: no order of the
    input (cameras, points or observations) retains the original's locality. The cost of
    every parameter set is unchanged. Adds ``camera_perm`` / ``point_perm``: new camera j is
    the original camera ``camera_perm[j]`` (points alike).
    """
    rng = np.random.default_rng(seed)
    n_cam, n_pt = len(problem["cameras"]), len(problem["points"])
    camera_perm, point_perm = rng.permutation(n_cam), rng.permutation(n_pt)
    cam_new, pt_new = np.empty(n_cam, np.int64), np.empty(n_pt, np.int64)
    cam_new[camera_perm], pt_new[point_perm] = np.arange(n_cam), np.arange(n_pt)
    ci, pi = cam_new[problem["camera_index"]], pt_new[problem["point_index"]]
    sort = np.lexsort((pi, ci))
    out = dict(problem, cameras=problem["cameras"][camera_perm], points=problem["points"][point_perm],
               camera_index=ci[sort], point_index=pi[sort], pixels=problem["pixels"][sort],
               camera_perm=camera_perm, point_perm=point_perm)
    if "true_cameras" in problem:
        out["true_cameras"] = problem["true_cameras"][camera_perm]
    if "true_points" in problem:
        out["true_points"] = problem["true_points"][point_perm]
    return out


def make_unordered(num_cameras: int, seed: int = 0) -> dict:
    """The "unordered-<n>" problem: "synthetic-<n>" (same seed) under random labels (`permute_bal`)."""
    return permute_bal(make_named(f"synthetic-{num_cameras}", seed=seed), seed=seed + 1)
