"""Checks of a calibrated rig that need no board pose: the epipolar distance of corners seen by
two cameras, the board squares measured by triangulation (ranging), and both on frames held
out of the joint adjustment.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .adjust import RigObservations
    from .calibrate import RigCalibration


def _normalized(model, params, pixels):
    from ..calib._refine import unproject

    xy = unproject(model, params, pixels)
    return xy[:, :2] / xy[:, 2:3] if xy.shape[1] == 3 else xy


def essential(R, t) -> np.ndarray:
    """E = [t]x R for x2 = R x1 + t (x2^T E x1 = 0 on normalised points)."""
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return tx @ R


def fundamental(K1, K2, R, t) -> np.ndarray:
    """F = K2^-T E K1^-1 (x2^T F x1 = 0 on undistorted pixels)."""
    return np.linalg.inv(K2).T @ essential(R, t) @ np.linalg.inv(K1)


def _pairs_of(rc: RigCalibration, a: int, b: int):
    """Corner correspondences (point id, frame, pixel in a, pixel in b) between cameras a, b."""
    o = rc.obs
    key_a = {(int(f), int(i)): k for k, (c, f, i) in enumerate(zip(o.camera, o.frame, rc.point_ids)) if c == a}
    ka, kb = [], []
    for k, (c, f, i) in enumerate(zip(o.camera, o.frame, rc.point_ids)):
        if c == b and (int(f), int(i)) in key_a:
            ka.append(key_a[(int(f), int(i))])
            kb.append(k)
    return np.asarray(ka, int), np.asarray(kb, int)


def epipolar_distances(rc: RigCalibration, a: int, b: int) -> np.ndarray:
    """Distances (px, in camera b's undistorted pixels) of corners seen by b from the
    epipolar lines of the same corners seen by a."""
    from ..calib.calibrate import pinhole_of

    ka, kb = _pairs_of(rc, a, b)
    if not len(ka):
        return np.zeros(0)
    s = rc.solution
    Rab = s.sensor_from_rig_R[b] @ s.sensor_from_rig_R[a].T
    tab = s.sensor_from_rig_t[b] - Rab @ s.sensor_from_rig_t[a]
    E = essential(Rab, tab)
    xa = _normalized(rc.model, s.intrinsics[a], rc.obs.pixels[ka])
    xb = _normalized(rc.model, s.intrinsics[b], rc.obs.pixels[kb])
    ha = np.concatenate([xa, np.ones((len(xa), 1))], 1)
    hb = np.concatenate([xb, np.ones((len(xb), 1))], 1)
    lines = ha @ E.T  # lines in b's normalised plane
    fx, fy, _, _ = pinhole_of(rc.model, s.intrinsics[b])
    # distance in b's pixels: scale the normalised line to pixel units
    num = np.sum(lines * hb, axis=1)
    den = np.hypot(lines[:, 0] / fx, lines[:, 1] / fy)
    return np.abs(num) / den


def triangulate_pair(rc: RigCalibration, a: int, b: int):
    """Midpoint triangulation of the corners seen by cameras a and b: (points in the rig
    frame (n, 3), frame (n,), point id (n,))."""
    ka, kb = _pairs_of(rc, a, b)
    s = rc.solution
    out = []
    for c, k in ((a, ka), (b, kb)):
        x = _normalized(rc.model, s.intrinsics[c], rc.obs.pixels[k])
        d_cam = np.concatenate([x, np.ones((len(x), 1))], 1)
        R, t = s.sensor_from_rig_R[c], s.sensor_from_rig_t[c]
        out.append((-R.T @ t, d_cam @ R))  # centre and ray directions in the rig frame
    (ca, da), (cb, db) = out
    P = np.zeros((len(ka), 3))
    for j in range(len(ka)):
        A = np.stack([da[j], -db[j]], 1)
        lam = np.linalg.lstsq(A, cb - ca, rcond=None)[0]
        P[j] = 0.5 * (ca + lam[0] * da[j] + cb + lam[1] * db[j])
    return P, rc.obs.frame[ka], rc.point_ids[ka]


def ranging_check(rc: RigCalibration, a: int = 0, b: int = 1, *, adjusted_frames: bool = True) -> dict:
    """The board's square size measured by triangulation: per frame, the corners seen by
    both cameras are triangulated and the board's known geometry fitted to them by a
    similarity (Umeyama); its scale times the true square is the measured square. Returns the
    mean and spread over frames (m) and the error of the mean in % of the true square."""
    from ..geometry.similarity import umeyama

    board = rc.board
    if board is None or len(rc.names) < 2:
        return {}
    P, frames, ids = triangulate_pair(rc, a, b)
    obj = board.object_points()
    scales = []
    for f in np.unique(frames):
        k = np.flatnonzero(frames == f)
        if len(k) < 6 or np.linalg.matrix_rank(obj[ids[k], :2] - obj[ids[k], :2].mean(0), tol=1e-9) < 2:
            continue
        scales.append(umeyama(obj[ids[k]], P[k])[0])
    if not scales:
        return {}
    scales = np.asarray(scales)
    sq = board.square_m
    out = {"cameras": [rc.names[a], rc.names[b]], "num_frames": int(len(scales)),
           "square_true_m": float(sq), "square_mean_m": float(np.mean(scales) * sq),
           "square_std_m": float(np.std(scales) * sq),
           "per_frame_square_m": (scales * sq).tolist(),
           "error_percent": float((np.mean(scales) - 1.0) * 100.0)}
    if adjusted_frames:  # multi-view consistency: triangulated corners vs the board at its adjusted pose
        s = rc.solution
        known = np.einsum("nij,nj->ni", s.rig_from_board_R[frames], obj[ids]) + s.rig_from_board_t[frames]
        dist = np.linalg.norm(P - known, axis=1)
        out.update(triangulated_vs_board_rms_m=float(np.sqrt(np.mean(dist * dist))),
                   triangulated_vs_board_max_m=float(dist.max()))
    return out


def holdout_check(rc: RigCalibration, obs: RigObservations, point_ids, frames: list[int]) -> dict:
    """Validation on frames left out of the joint adjustment: the epipolar error of their
    corners under the calibrated rig (no board pose needed) beside the adjusted frames', and the
    ranging check (board square by triangulation) on them."""
    v = dataclasses.replace(rc, obs=obs, point_ids=np.asarray(point_ids))
    epi = {c: epipolar_distances(v, 0, c) for c in range(1, len(rc.names))}
    d = np.concatenate([x for x in epi.values() if x.size] or [np.zeros(0)])
    rms = float(np.sqrt(np.mean(d * d))) if d.size else float("nan")
    train = rc.epipolar_rms_px
    return {"frames": [int(f) for f in frames], "num_corners": int(len(obs)),
            "epipolar_rms_px": rms, "epipolar_rms_px_adjusted_frames": train,
            "epipolar_ratio": rms / train if train > 0 else float("nan"),
            "epipolar_rms_px_per_camera": {rc.names[c]: float(np.sqrt(np.mean(x * x)))
                                           for c, x in epi.items() if x.size},
            "ranging": ranging_check(v, 0, 1, adjusted_frames=False) if epi.get(1, np.zeros(0)).size else {}}
