"""Simulated hand-eye sessions with known truth (tests, benchmarks).

The camera looks at a board (default 9 x 6 corners, 25 mm) from 0.35-0.6 m at each station:
its centre on a cap of directions up to `max_tilt_deg` from the board normal, its optical axis
through a point near the board centre, rolled at random (so the relative rotations turn about
many axes). The robot pose follows from the truth, B_s = Y C_s^-1 X^-1 (eye in hand) or
X C_s Y^-1 (eye to hand), and is measured with Gaussian noise: a rotation exp(n) B_s with
n ~ N(0, robot_sigma_rad^2 I) and a translation t + N(0, robot_sigma_m^2 I). Corners get
N(0, noise_px^2) per axis (OpenCV pixel convention).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .closed_form import _compose, _inv

DEFAULT_MODEL = "OPENCV"
DEFAULT_PARAMS = np.array([820.0, 818.0, 639.5, 479.5, -0.12, 0.05, 0.0005, -0.0003])
DEFAULT_SIZE = (1280, 960)


def _rodrigues(w) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


@dataclasses.dataclass
class HandEyeSession:
    """Truth and measurements. x_*/y_*: X and Y (see closed_form's conventions); robot_*:
    measured base_from_gripper (n, 3, 3)/(n, 3) m, robot_*_true without noise; cam_*_true:
    cam_from_board; pixels (n, n_pt, 2) noisy; object_points (n_pt, 3) board m."""

    model: str
    params: np.ndarray
    width: int
    height: int
    eye_to_hand: bool
    x_rotation: np.ndarray
    x_translation: np.ndarray
    y_rotation: np.ndarray
    y_translation: np.ndarray
    robot_rotation: np.ndarray
    robot_translation: np.ndarray
    robot_rotation_true: np.ndarray
    robot_translation_true: np.ndarray
    cam_rotation_true: np.ndarray
    cam_translation_true: np.ndarray
    object_points: np.ndarray
    pixels: np.ndarray
    pixels_true: np.ndarray

    @property
    def names(self) -> list[str]:
        return [f"station{i:03d}" for i in range(len(self.pixels))]


def board_points(cols: int = 9, rows: int = 6, square_m: float = 0.025) -> np.ndarray:
    """(cols * rows, 3) inner corners of a chessboard on z = 0 (m)."""
    g = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * square_m
    return np.concatenate([g, np.zeros((len(g), 1))], 1).astype(np.float64)


def simulate_handeye(num_stations: int = 12, *, seed: int = 0, eye_to_hand: bool = False,
                     noise_px: float = 0.5, robot_sigma_deg: float = 0.01,
                     robot_sigma_m: float = 1e-4, model: str = DEFAULT_MODEL, params=None,
                     size=DEFAULT_SIZE, max_tilt_deg: float = 40.0, truth_seed: int | None = None,
                     margin_px: float = 20.0) -> HandEyeSession:
    """A simulated session (see module docstring). `truth_seed` fixes X, Y and the stations
    (default: `seed`) while `seed` draws the noise, so Monte Carlo trials share one geometry."""
    from ..calib._refine import project_views

    params = DEFAULT_PARAMS if params is None else np.asarray(params, np.float64)
    w_px, h_px = size
    geo = np.random.default_rng(seed if truth_seed is None else truth_seed)
    rng = np.random.default_rng(seed + 7919 if truth_seed is not None else seed + 1)
    obj = board_points()
    centre = obj.mean(0)
    if eye_to_hand:  # X = base_from_camera, Y = gripper_from_board
        x_R = _rodrigues(geo.normal(0, 0.6, 3))
        x_t = np.array([0.8, -0.3, 0.9]) + geo.normal(0, 0.05, 3)
        y_R = _rodrigues(geo.normal(0, 0.5, 3))
        y_t = np.array([0.02, -0.05, 0.12]) + geo.normal(0, 0.01, 3)
    else:  # X = gripper_from_camera, Y = base_from_board
        x_R = _rodrigues(geo.normal(0, 0.4, 3))
        x_t = np.array([0.05, -0.03, 0.12]) + geo.normal(0, 0.01, 3)
        y_R = _rodrigues(geo.normal(0, 0.5, 3))
        y_t = np.array([0.6, 0.1, -0.1]) + geo.normal(0, 0.05, 3)
    cam_R, cam_t, pix_true = [], [], []
    tries = 0
    while len(cam_R) < num_stations:
        tries += 1
        if tries > 500 * num_stations:
            raise ValueError("simulate_handeye: could not place the board in view.")
        tilt = np.radians(max_tilt_deg) * np.sqrt(geo.uniform())
        az = geo.uniform(0, 2 * np.pi)
        d = geo.uniform(0.35, 0.6)
        # camera centre in the board frame, on the side the board's -z faces (board z away
        # from the camera)
        direction = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
        look_at = centre + np.append(geo.normal(0, 0.02, 2), 0.0)
        c = look_at + d * direction
        z = (look_at - c) / np.linalg.norm(look_at - c)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        board_from_cam = np.stack([x, np.cross(z, x), z], 1) @ _rodrigues([0, 0, geo.uniform(-np.pi, np.pi)])
        R = board_from_cam.T
        t = -R @ c
        uv, valid = project_views(model, params, R[None], t[None], obj, np.zeros(len(obj), np.int64))
        inside = (np.all(valid) and uv[:, 0].min() > margin_px and uv[:, 1].min() > margin_px
                  and uv[:, 0].max() < w_px - 1 - margin_px and uv[:, 1].max() < h_px - 1 - margin_px)
        if not inside:
            continue
        cam_R.append(R)
        cam_t.append(t)
        pix_true.append(uv)
    cam_R, cam_t, pix_true = np.array(cam_R), np.array(cam_t), np.array(pix_true)
    ciR, cit = _inv(cam_R, cam_t)
    if eye_to_hand:
        yiR, yit = _inv(y_R, y_t)
        bR, bt = _compose(*_compose(x_R, x_t, cam_R, cam_t), yiR, yit)
    else:
        xiR, xit = _inv(x_R, x_t)
        bR, bt = _compose(*_compose(y_R, y_t, ciR, cit), xiR, xit)
    sig_r = np.radians(robot_sigma_deg)
    mR = np.array([_rodrigues(rng.normal(0, sig_r, 3)) @ r for r in bR]) if sig_r > 0 else bR.copy()
    mt = bt + rng.normal(0, robot_sigma_m, bt.shape) if robot_sigma_m > 0 else bt.copy()
    pix = pix_true + (rng.normal(0, noise_px, pix_true.shape) if noise_px > 0 else 0.0)
    return HandEyeSession(model, params, w_px, h_px, eye_to_hand, x_R, x_t, y_R, y_t, mR, mt, bR, bt,
                          cam_R, cam_t, obj, pix, pix_true)
