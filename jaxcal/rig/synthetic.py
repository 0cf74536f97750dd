"""Simulated rig sessions with known truth (tests, benchmarks): a board moved in front of a
rig of cameras; each camera keeps the corners it sees (inside the frame, in front of it), so
non-overlapping cameras see different parts of one board in the same frame."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..calib.checkerboard import Board
from ..calib.synthetic import _rot
from .adjust import RigObservations, project_rig


@dataclasses.dataclass
class SimulatedRig:
    model: str
    intrinsics: np.ndarray  # (C, P) truth
    sizes: list  # [(width, height)] per camera
    sensor_from_rig_R: np.ndarray  # (C, 3, 3) truth
    sensor_from_rig_t: np.ndarray  # (C, 3)
    rig_from_board_R: np.ndarray  # (F, 3, 3) truth
    rig_from_board_t: np.ndarray  # (F, 3)
    obs: RigObservations  # noisy pixels
    pixels_true: np.ndarray
    point_ids: np.ndarray  # (n,) board point ids
    board: Board


def stereo_extrinsics(baseline_m: float = 0.12, yaw_deg: float = 2.0, seed: int = 0):
    """(R (2, 3, 3), t (2, 3)) sensor_from_rig of a stereo pair: the left camera the
    reference, the right one `baseline_m` to its right (x), slightly turned."""
    rng = np.random.default_rng(seed)
    R1 = _rot(1, np.radians(yaw_deg)) @ _rot(0, rng.uniform(-0.01, 0.01)) @ _rot(2, rng.uniform(-0.01, 0.01))
    C1 = np.array([baseline_m, rng.uniform(-0.003, 0.003), rng.uniform(-0.003, 0.003)])
    return np.stack([np.eye(3), R1]), np.stack([np.zeros(3), -R1 @ C1])


def ring_extrinsics(num_cameras: int, yaw_step_deg: float, spacing_m: float = 0.1):
    """Cameras side by side along x, each turned `yaw_step_deg` further about y (camera 0 the
    reference): overlapping views for small steps, disjoint for large ones."""
    Rs, ts = [], []
    for c in range(num_cameras):
        R = _rot(1, np.radians(c * yaw_step_deg))
        C = np.array([c * spacing_m, 0.0, 0.0])
        Rs.append(R)
        ts.append(-R @ C)
    return np.stack(Rs), np.stack(ts)


def simulate_rig(model, intrinsics, sizes, sensor_from_rig, board: Board, *, num_frames: int = 12,
                 noise_px: float = 0.3, seed: int = 0, distance_m=(0.5, 0.9),
                 max_tilt_deg: float = 35.0, lateral_m: float = 0.15, aim_yaw_deg=(0.0, 0.0),
                 min_points: int = 6, margin_px: float = 5.0) -> SimulatedRig:
    """A board moved in front of the rig (rig_from_board: board centre at a random point
    `distance_m` ahead along a direction yawed within `aim_yaw_deg`, tilted up to
    `max_tilt_deg`); each camera keeps the corners inside its frame (at least `min_points`,
    not collinear, or none). Frames seen by no camera are redrawn."""
    from ..camera import get_model

    m = get_model(model)
    K = np.asarray(intrinsics, np.float64).reshape(-1, m.num_params)
    Rs, ts = (np.asarray(a, np.float64) for a in sensor_from_rig)
    C = len(K)
    rng = np.random.default_rng(seed)
    obj = board.object_points()
    centre = obj.mean(0)
    Rf, tf, cams, frames, ids, uvs = [], [], [], [], [], []
    tries = 0
    while len(Rf) < num_frames:
        tries += 1
        if tries > 500 * num_frames:
            raise ValueError("simulate_rig: could not place the board in view of the rig.")
        yaw = np.radians(rng.uniform(*aim_yaw_deg))
        d = rng.uniform(*distance_m)
        aim = _rot(1, yaw)
        tilt = np.radians(max_tilt_deg)
        R = aim @ _rot(0, rng.uniform(-tilt, tilt)) @ _rot(1, rng.uniform(-tilt, tilt)) @ \
            _rot(2, rng.uniform(-np.pi / 8, np.pi / 8))
        pos = aim @ np.array([rng.uniform(-lateral_m, lateral_m), rng.uniform(-lateral_m, lateral_m) * 0.6, d])
        t = pos - R @ centre
        f = len(Rf)
        got = []
        for c in range(C):
            w, h = sizes[c]
            uv = project_rig(m.name, K, Rs, ts, R[None], t[None], np.full(len(obj), c),
                             np.zeros(len(obj), int), obj)
            Rc = Rs[c] @ R
            z = obj @ Rc.T @ np.array([0, 0, 1.0]) + (Rs[c] @ t + ts[c])[2]
            # facing the camera (board normal towards it) and in the frame
            normal_cam = Rc[:, 2]
            faces = normal_cam @ (Rs[c] @ t + ts[c]) > 0 or True
            ok = (z > 0.05) & (uv[:, 0] > margin_px) & (uv[:, 1] > margin_px) & \
                 (uv[:, 0] < w - 1 - margin_px) & (uv[:, 1] < h - 1 - margin_px) & faces
            sel = np.flatnonzero(ok)
            if len(sel) < min_points or np.linalg.matrix_rank(obj[sel, :2] - obj[sel, :2].mean(0), tol=1e-9) < 2:
                continue
            got.append((c, sel, uv[sel]))
        if not got:
            continue
        Rf.append(R)
        tf.append(t)
        for c, sel, uv in got:
            cams.append(np.full(len(sel), c))
            frames.append(np.full(len(sel), f))
            ids.append(sel)
            uvs.append(uv)
    cams, frames, ids, uv = (np.concatenate(a) for a in (cams, frames, ids, uvs))
    noisy = uv + rng.normal(0.0, noise_px, uv.shape)
    return SimulatedRig(m.name, K, list(sizes), Rs, ts, np.stack(Rf), np.stack(tf),
                        RigObservations(cams, frames, obj[ids], noisy), uv, ids, board)


def rig_detections(sim: SimulatedRig, names=None) -> dict:
    """{camera name: [Detection per frame]} of a simulated session (image names
    "<camera>_<frame>.png"; found=False where the camera did not see the board)."""
    from ..calib.checkerboard import Detection

    C = len(sim.intrinsics)
    names = list(names or [f"cam{c}" for c in range(C)])
    F = len(sim.rig_from_board_R)
    out = {}
    for c, n in enumerate(names):
        w, h = sim.sizes[c]
        dets = []
        for f in range(F):
            k = np.flatnonzero((sim.obs.camera == c) & (sim.obs.frame == f))
            name = f"{n}_{f:03d}.png"
            if len(k):
                dets.append(Detection(name, True, sim.obs.pixels[k], sim.point_ids[k], w, h))
            else:
                dets.append(Detection(name, False, np.zeros((0, 2)), np.zeros(0, np.int64), w, h,
                                      message="pattern not found, skipped"))
        out[n] = dets
    return out


def pixel_rays(model, params, width: int, height: int, supersample: int = 2) -> np.ndarray:
    """Camera rays (height*ss * width*ss, 3) of sub-pixel samples (OpenCV pixel convention):
    cv2.undistortPoints for OpenCV-mappable models, else jaxcal's cam_from_img."""
    import cv2

    from ..calib._refine import unproject
    from ..calib.calibrate import pinhole_of
    from ..camera import get_model
    from ..io.opencv import opencv_distortion

    ss = supersample
    u, v = np.meshgrid((np.arange(width * ss) + 0.5) / ss - 0.5, (np.arange(height * ss) + 0.5) / ss - 0.5)
    pix = np.stack([u.ravel(), v.ravel()], -1)
    dist = opencv_distortion(model, params)
    m = get_model(model)
    if dist is not None and dist[0] == "pinhole":
        fx, fy, cx, cy = pinhole_of(m.name, params)
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 20, 1e-9)
        xy = cv2.undistortPoints(pix.reshape(-1, 1, 2), K, dist[1], None, None, None, crit).reshape(-1, 2)
        return np.concatenate([xy, np.ones((len(xy), 1))], 1)
    d = unproject(m.name, params, pix)
    return np.concatenate([d, np.ones((len(d), 1))], 1) if d.shape[1] == 2 else d


def render_board(rays, width: int, height: int, R, t, board: Board, *, supersample: int = 2,
                 background: int = 110) -> np.ndarray:
    """A greyscale (height, width) uint8 image of a chessboard `board` seen with cam_from_board
    (R, t): each sub-pixel ray (`pixel_rays`) is intersected with the board plane and shaded
    black/white, with a white margin of one square around the squares; samples averaged
    (anti-aliasing)."""
    ss = supersample
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64)
    db = rays @ R  # ray directions in board coordinates: R^T d
    ob = -R.T @ t  # camera centre in board coordinates
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -ob[2] / db[:, 2]
    hit = np.isfinite(lam) & (lam > 0)
    X = ob[None, :2] + np.where(hit, lam, 0.0)[:, None] * db[:, :2]
    sq = board.square_m
    i = np.where(hit, np.floor(X[:, 0] / sq), -1e9)
    j = np.where(hit, np.floor(X[:, 1] / sq), -1e9)
    on_squares = hit & (i >= -1) & (i <= board.cols - 1) & (j >= -1) & (j <= board.rows - 1)
    on_margin = hit & (i >= -2) & (i <= board.cols) & (j >= -2) & (j <= board.rows)
    val = np.full(len(rays), float(background))
    val[on_margin] = 255.0
    val[on_squares & (((i + j) % 2) == 0)] = 0.0
    img = val.reshape(height, ss, width, ss).mean(axis=(1, 3))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
