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


@dataclasses.dataclass
class BridgedSession:
    """Niu et al.'s set-up: camera 1 ("mounted") turns with the stage, camera 2 ("watcher",
    `watcher`, a `TurntableSession`) watches the small board on the stage at every position,
    and a large static board seen by both cameras at position 0 ties them.

    mounted_from_watcher (R, t): x_mounted = R x_watcher + t at position 0. The truth
    `direction`, `point_m` is the axis in the mounted camera's frame (point: the axis point
    closest to its centre). Occlusion (the small board in front of the large one) is not
    modelled."""

    watcher: TurntableSession
    mounted_params: np.ndarray
    mounted_width: int
    mounted_height: int
    mounted_from_watcher_R: np.ndarray
    mounted_from_watcher_t: np.ndarray
    large_object_points: np.ndarray  # (n, 3) large board frame, m
    watcher_large_pixels: np.ndarray  # (n, 2) noisy
    mounted_large_pixels: np.ndarray  # (n, 2) noisy
    direction: np.ndarray
    point_m: np.ndarray
    mounted_large_pixels_all: np.ndarray | None = None  # (K, n, 2) noisy, every position
    mounted_large_visible: np.ndarray | None = None  # (K,) bool: the whole board in frame

    def mounted_large_views(self, idx=None):
        """The mounted camera's CornerViews of the large board at positions `idx` (those in
        frame), named as the watcher's positions."""
        from ..calib.corners_io import CornerView

        idx = range(self.watcher.num_positions) if idx is None else idx
        n = len(self.large_object_points)
        return [CornerView(self.watcher.names([k])[0], self.mounted_large_pixels_all[k].copy(),
                           self.large_object_points.copy(), np.arange(n))
                for k in idx if self.mounted_large_visible[k]]

    def large_views(self):
        """(watcher's, mounted camera's) CornerView of the large board."""
        from ..calib.corners_io import CornerView

        n = len(self.large_object_points)
        return (CornerView("watcher_large", self.watcher_large_pixels.copy(), self.large_object_points.copy(),
                           np.arange(n)),
                CornerView("mounted_large", self.mounted_large_pixels.copy(), self.large_object_points.copy(),
                           np.arange(n)))

    def mounted_calibration(self) -> dict:
        from ..io.calibration import calibration_dict_from_params

        return calibration_dict_from_params(self.watcher.model, self.mounted_width, self.mounted_height,
                                            self.mounted_params, pixel_origin="opencv",
                                            source="turntable simulation (mounted camera)")


def simulate_bridged_session(seed: int = 0, *, noise_px: float = 0.15, mounted_tilt_deg: float = 3.0,
                             mounted_focal_px: float = 2400.0, large_corners: tuple[int, int] = (9, 7),
                             large_square_m: float = 0.04, **watcher_kw) -> BridgedSession:
    """A `simulate_session` watcher plus a mounted camera on the axis (0.45 m along it from
    the watcher, looking along it, its optical axis `mounted_tilt_deg` off the rotation axis)
    and a large board ~1.5 m ahead of the mounted camera, tilted 20 deg, seen by both."""
    w = simulate_session(seed, noise_px=noise_px, **watcher_kw)
    rng = np.random.default_rng([seed, 7])
    m = get_model(w.model)
    d, p = w.direction, w.point_m
    # mounted camera: centre on the axis, z tilted off it, at position 0 (watcher frame)
    c1 = p + 0.45 * d
    Rd, _ = frame_from_axis(d, c1)  # rows: ex, ey, d
    az = rng.uniform(0, 2 * np.pi)
    t = np.radians(mounted_tilt_deg)
    z1 = np.cos(t) * d + np.sin(t) * (np.cos(az) * Rd[0] + np.sin(az) * Rd[1])
    x1 = np.cross(Rd[1], z1)
    x1 /= np.linalg.norm(x1)
    R1 = np.stack([x1, np.cross(z1, x1), z1])  # mounted_from_watcher rotation
    t1 = -R1 @ c1
    params1 = np.asarray(m.initial_params(w.width, w.height, mounted_focal_px), np.float64)
    params1[m.index("cx")] = (w.width - 1) / 2 + rng.uniform(-8, 8)
    params1[m.index("cy")] = (w.height - 1) / 2 + rng.uniform(-8, 8)
    if w.model == "OPENCV":
        params1[m.index("k1")], params1[m.index("k2")] = -0.08, 0.03
    nx, ny = large_corners
    gx, gy = np.meshgrid(np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2)
    obj = np.stack([gx.ravel(), gy.ravel(), np.zeros(nx * ny)], 1) * large_square_m
    # the large board in the mounted camera's frame: 1.5 m ahead, tilted 20 deg
    R_mb = rot_x(np.radians(20.0)) @ rot_z(rng.uniform(-0.3, 0.3))
    t_mb = np.array([0.0, 0.0, 1.5])
    R_wb, t_wb = R1.T @ R_mb, R1.T @ (t_mb - t1)  # watcher_from_large
    px = []
    for R, tt, params in ((R_wb, t_wb, w.params), (R_mb, t_mb, params1)):
        uv, ok = img_from_cam(w.model, params, obj @ R.T + tt)
        uv = np.asarray(uv)
        if not np.all(np.asarray(ok)) or np.any(uv < 0) or np.any(uv[:, 0] > w.width - 1) or \
                np.any(uv[:, 1] > w.height - 1):
            raise ValueError("simulate_bridged_session: a large-board corner leaves an image; "
                             "choose a smaller large board.")
        px.append(uv + rng.normal(scale=noise_px, size=uv.shape))
    # the mounted camera at position k: mounted_k_from_watcher = T inv(A) Rz(theta_k)^T A
    Ra, ta = frame_from_axis(d, p)
    allpx, vis = [], []
    for k, a in enumerate(np.radians(w.angle_deg)):
        Rk = R1 @ Ra.T @ rot_z(a).T @ Ra
        tk = R1 @ (Ra.T @ (rot_z(a).T @ ta - ta)) + t1
        Rb, tb = Rk @ R_wb, Rk @ t_wb + tk
        uv, ok = img_from_cam(w.model, params1, obj @ Rb.T + tb)
        uv = np.asarray(uv)
        vis.append(bool(np.all(np.asarray(ok)) and np.all(uv >= 0) and np.all(uv[:, 0] <= w.width - 1)
                        and np.all(uv[:, 1] <= w.height - 1)))
        allpx.append(uv + rng.normal(scale=noise_px, size=uv.shape))
    allpx = np.asarray(allpx)
    allpx[0] = px[1]  # position 0's view is the one drawn above
    d1 = R1 @ d
    p1 = R1 @ p + t1
    p1 = p1 - (p1 @ d1) * d1  # closest to the mounted camera's centre (its origin)
    return BridgedSession(mounted_large_pixels_all=allpx, mounted_large_visible=np.asarray(vis),watcher=w, mounted_params=params1, mounted_width=w.width,
                          mounted_height=w.height, mounted_from_watcher_R=R1, mounted_from_watcher_t=t1,
                          large_object_points=obj, watcher_large_pixels=px[0], mounted_large_pixels=px[1],
                          direction=d1, point_m=p1)
