"""Simulated calibration-target sessions with known truth (for tests, benchmarks and the
pre-calibration scenarios of the simulator).

A view places the board in front of the camera: its centre on the ray through a random pixel,
its normal turned towards the camera and then tilted by up to `max_tilt_deg`, rotated in plane
at random. Views whose corners leave the frame (or, with `max_theta_deg`, lie too far off axis)
are redrawn. Pixels are in OpenCV's convention; noise is isotropic Gaussian `noise_px`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import get_model
from ._refine import project_views, unproject
from .checkerboard import Board


@dataclasses.dataclass
class SimulatedView:
    image: str
    pixels: np.ndarray  # (n, 2) noisy
    pixels_true: np.ndarray  # (n, 2)
    point_ids: np.ndarray
    object_points: np.ndarray  # (n, 3)
    rotation: np.ndarray  # (3, 3) cam_from_board (truth)
    translation: np.ndarray  # (3,)
    found: bool = True
    touches_edge: bool = False


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def simulate_session(model, params, width: int, height: int, board: Board | None = None, *,
                     num_views: int = 13, noise_px: float = 0.3, seed: int = 0,
                     max_tilt_deg: float = 45.0, fill: tuple[float, float] = (0.35, 0.7),
                     max_theta_deg: float | None = None, margin_px: float = 5.0,
                     spread: float = 0.8) -> list[SimulatedView]:
    """`num_views` simulated detections of `board` (default 9x6, 25 mm) by a camera with
    `model`/`params` (OpenCV pixel convention).

    fill: range of the board's apparent size as a fraction of the frame diagonal (sets the
    distance). spread: fraction of the frame over which board centres are spread.
    max_theta_deg: reject views with a corner further off axis (e.g. 85 for cv2.fisheye, which
    cannot take points at or beyond 90 degrees).
    """
    m = get_model(model)
    board = board or Board()
    rng = np.random.default_rng(seed)
    obj = board.object_points()
    centre = obj.mean(0)
    size = float(np.linalg.norm(obj.max(0) - obj.min(0)))
    fx = float(np.asarray(params)[m.index(m.focal_names[0])])
    diag = float(np.hypot(width, height))
    views: list[SimulatedView] = []
    tries = 0
    while len(views) < num_views:
        tries += 1
        if tries > 200 * num_views:
            raise ValueError("simulate_session: could not place the board in view; lower fill "
                             "or max_tilt_deg, or use a wider camera.")
        target = np.array([width / 2 + (rng.uniform() - 0.5) * spread * width,
                           height / 2 + (rng.uniform() - 0.5) * spread * height])
        ray = unproject(m, params, target[None])[0]
        ray = np.append(ray, 1.0) if ray.shape[0] == 2 else ray
        ray = ray / np.linalg.norm(ray)
        # distance for an apparent size of `fill` x diagonal (near the axis)
        d = size * fx / (rng.uniform(*fill) * diag)
        z = ray
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        base = np.stack([x, np.cross(z, x), z], 1)  # board z along the viewing ray (faces camera)
        tilt = np.radians(max_tilt_deg)
        R = base @ _rot(0, rng.uniform(-tilt, tilt)) @ _rot(1, rng.uniform(-tilt, tilt)) @ \
            _rot(2, rng.uniform(-np.pi / 6, np.pi / 6))
        t = d * ray - R @ centre
        pc = obj @ R.T + t
        if max_theta_deg is not None:
            theta = np.degrees(np.arctan2(np.linalg.norm(pc[:, :2], axis=1), pc[:, 2]))
            if np.any(theta > max_theta_deg):
                continue
        uv, valid = project_views(m, params, R[None], t[None], obj, np.zeros(len(obj), np.int64))
        inside = ((uv[:, 0] > margin_px) & (uv[:, 1] > margin_px) & (uv[:, 0] < width - 1 - margin_px)
                  & (uv[:, 1] < height - 1 - margin_px))
        if not (np.all(valid) and np.all(inside) and np.all(pc[:, 2] > 0)):
            continue
        noisy = uv + rng.normal(0, noise_px, uv.shape)
        views.append(SimulatedView(f"sim{len(views):03d}", noisy, uv, np.arange(len(obj)), obj.copy(),
                                   R, t))
    return views
