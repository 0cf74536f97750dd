"""Rendered turntable sessions with known truth (tests and benchmarks).

A planar board is mounted on a rotary stage in front of one camera, as in Niu et al.'s
set-up seen from the watching camera: the rotation axis runs roughly along the camera's
viewing direction, the board is mounted off the axis and tilted against the plane normal to
it, so that it stays in view all round the circle and its corners lie at different heights
along the axis (each corner draws its own circle, the circle centres a line). Position k is
the stage at `angle_deg[k]` (right-handed about `direction`).

Frames: axis_from_camera A maps camera points into the axis frame (z = the rotation axis,
origin a point on it); the board pose at position k is
cam_from_board_k = inv(A) Rz(theta_k) A cam_from_board_0. Pixels use OpenCV's convention
(the centre of the top-left pixel is (0, 0)); noise is isotropic Gaussian `noise_px`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import get_model, img_from_cam


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def frame_from_axis(direction, point) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of an axis_from_camera frame whose z is `direction` and whose origin is `point`
    (camera frame): x_axis = R x_cam + t. Its roll about z is arbitrary (a gauge freedom)."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    helper = np.eye(3)[int(np.argmin(np.abs(d)))]
    ex = np.cross(helper, d)
    ex /= np.linalg.norm(ex)
    R = np.stack([ex, np.cross(d, ex), d])
    return R, -R @ np.asarray(point, np.float64)


@dataclasses.dataclass
class TurntableSession:
    """A rendered session: corners of every position plus the truth."""

    model: str
    params: np.ndarray  # (num_params,) OpenCV pixel origin
    width: int
    height: int
    object_points: np.ndarray  # (n_pt, 3) board frame, m
    pixels: np.ndarray  # (K, n_pt, 2) noisy, px
    pixels_true: np.ndarray  # (K, n_pt, 2)
    angle_deg: np.ndarray  # (K,) true stage angles (position 0 at 0)
    direction: np.ndarray  # (3,) true axis direction, camera frame, unit
    point_m: np.ndarray  # (3,) true point of the axis closest to the camera centre
    cam_from_board_R: np.ndarray  # (K, 3, 3)
    cam_from_board_t: np.ndarray  # (K, 3)
    noise_px: float

    @property
    def num_positions(self) -> int:
        return len(self.angle_deg)

    def names(self, idx=None) -> list[str]:
        idx = range(self.num_positions) if idx is None else idx
        return [f"pos{int(k):02d}" for k in idx]

    def npz_arrays(self, idx=None) -> dict:
        """What a corners.npz of positions `idx` holds (`jaxcal.calib.corners_io` format)."""
        idx = np.arange(self.num_positions) if idx is None else np.asarray(idx)
        return dict(object_points=self.object_points, image_points=self.pixels[idx],
                    image_size=np.array([self.width, self.height]),
                    image_names=np.array(self.names(idx)))

    def calibration(self) -> dict:
        """The camera's calibration.json content (the true intrinsics, held fixed)."""
        from ..io.calibration import calibration_dict_from_params

        return calibration_dict_from_params(self.model, self.width, self.height, self.params,
                                            pixel_origin="opencv", source="turntable simulation")

    def corner_views(self, idx=None):
        """`jaxcal.calib.corners_io.CornerView`s of positions `idx` (all corners seen)."""
        from ..calib.corners_io import CornerView

        idx = np.arange(self.num_positions) if idx is None else np.asarray(idx)
        n = len(self.object_points)
        return [CornerView(name, self.pixels[k].copy(), self.object_points.copy(), np.arange(n))
                for name, k in zip(self.names(idx), idx)]


def simulate_session(seed: int = 0, *, noise_px: float = 0.15, num_positions: int = 24,
                     step_deg: float = 15.0, model: str = "OPENCV", focal_px: float = 3200.0,
                     width: int = 1280, height: int = 1024, distance_m: float = 0.7,
                     board_corners: tuple[int, int] = (9, 7), square_m: float = 0.012,
                     board_tilt_deg: float = 35.0, offset_m: float = 0.03,
                     axis_tilt_deg: float = 5.0) -> TurntableSession:
    """A turntable session like the paper's: a 1/2" camera (1280 x 1024 px, 5 um pixels) with a
    16 mm lens (focal 3200 px), a ~100 mm board at ~0.7 m, `num_positions` stage positions
    `step_deg` apart. The axis is tilted by `axis_tilt_deg` from the optical axis in a random
    direction and passes within a few cm of it; the board sits `offset_m` off the axis, tilted
    `board_tilt_deg` against the plane normal to it. Raises ValueError if a corner leaves the
    image (choose a smaller board, offset or tilt)."""
    rng = np.random.default_rng(seed)
    m = get_model(model)
    params = np.asarray(m.initial_params(width, height, focal_px), np.float64)
    params[m.index("cx")] = (width - 1) / 2 + rng.uniform(-8, 8)
    params[m.index("cy")] = (height - 1) / 2 + rng.uniform(-8, 8)
    if model == "OPENCV":
        params[m.index("k1")], params[m.index("k2")] = -0.12, 0.08
        params[m.index("p1")], params[m.index("p2")] = 2e-4, -1e-4
    az = rng.uniform(0, 2 * np.pi)
    tilt = np.radians(axis_tilt_deg)
    direction = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    on_axis = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), distance_m])
    Ra, ta = frame_from_axis(direction, on_axis)
    nx, ny = board_corners
    gx, gy = np.meshgrid(np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2)
    obj = np.stack([gx.ravel(), gy.ravel(), np.zeros(nx * ny)], 1) * square_m
    obj = obj + np.array([(nx - 1) / 2, (ny - 1) / 2, 0]) * square_m  # origin at a corner
    # the board in the axis frame at angle 0: centred `offset_m` off the axis, tilted about
    # its x axis; its plane faces the camera (which looks along +z of the axis frame)
    phi = rng.uniform(0, 2 * np.pi)
    R_ab = rot_z(phi) @ rot_x(np.radians(board_tilt_deg))
    centre = rot_z(phi) @ np.array([0.0, offset_m, 0.0])
    t_ab = centre - R_ab @ obj.mean(0)
    angles = np.arange(num_positions) * step_deg
    Rs, ts, px = [], [], []
    for a in np.radians(angles):
        R_ax = rot_z(a) @ R_ab  # axis_from_board at this angle
        t_ax = rot_z(a) @ t_ab
        R = Ra.T @ R_ax
        t = Ra.T @ (t_ax - ta)
        pc = obj @ R.T + t
        uv, ok = img_from_cam(model, params, pc)
        uv = np.asarray(uv)
        if not np.all(np.asarray(ok)) or np.any(uv < 0) or np.any(uv[:, 0] > width - 1) or \
                np.any(uv[:, 1] > height - 1):
            raise ValueError("simulate_session: a corner leaves the image; choose a smaller "
                             "board, offset or tilt.")
        Rs.append(R)
        ts.append(t)
        px.append(uv)
    px = np.asarray(px)
    noisy = px + rng.normal(scale=noise_px, size=px.shape)
    point = on_axis - (on_axis @ direction) * direction
    return TurntableSession(model=model, params=params, width=width, height=height,
                            object_points=obj, pixels=noisy, pixels_true=px, angle_deg=angles,
                            direction=direction, point_m=point, cam_from_board_R=np.asarray(Rs),
                            cam_from_board_t=np.asarray(ts), noise_px=float(noise_px))
