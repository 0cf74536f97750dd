"""Robot poses for hand-eye calibration: the CSV reader and the checks every input passes.

poses.csv: a header ``image,qw,qx,qy,qz,tx,ty,tz`` and one row per station: the robot's
base_from_gripper pose (unit quaternion, Hamilton, w first; translation in metres) when the
image `image` was taken. Checks (all raise ValueError naming the row or image and the fix):

* rotations must be orthonormal: a quaternion whose norm is off 1 by more than
  `QUAT_NORM_TOL`, or a matrix with |R^T R - I| > `ORTHO_TOL` or det < 0;
* translations in metres: a robot's reach is a few metres, so station positions further than
  `MAX_REACH_M` from the base (or, against the board views, a motion scale 1000x off) mean
  millimetres and are refused;
* at least 3 stations whose relative rotations turn about two distinct axes: otherwise
  AX = XB leaves X's rotation about the one axis (and the translation along it) undetermined.
"""

from __future__ import annotations

import csv
import dataclasses
import os
from pathlib import Path

import numpy as np

from ..io import FormatError

COLUMNS = ("image", "qw", "qx", "qy", "qz", "tx", "ty", "tz")
QUAT_NORM_TOL = 1e-4  # |q| - 1: a quaternion printed with 6 decimals stays well inside
ORTHO_TOL = 1e-6  # max |R^T R - I| for rotation matrices
MAX_REACH_M = 10.0  # no robot station is 10 m from its base: such values are millimetres
UNIT_RATIO = 50.0  # robot vs camera motion scale beyond this: mixed units
MIN_ROTATION_DEG = 2.0  # relative rotations smaller than this carry no axis
MIN_AXIS_ANGLE_DEG = 5.0  # two axes closer than this (or opposite) count as one


@dataclasses.dataclass
class RobotPoses:
    """base_from_gripper per station: names (n,), rotation (n, 3, 3), translation (n, 3) m;
    where[i] says where station i came from (for messages: "poses.csv:5")."""

    names: list[str]
    rotation: np.ndarray
    translation: np.ndarray
    where: list[str]


def quat_to_matrix(q) -> np.ndarray:
    """(n, 3, 3) from unit quaternions (n, 4) w, x, y, z (numpy)."""
    q = np.asarray(q, np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def matrix_to_quat(R) -> np.ndarray:
    """(n, 4) unit quaternions w >= 0 from rotation matrices (n, 3, 3) (numpy)."""

    from ..geometry import so3_np

    return so3_np.quat_from_matrix(R)


def read_robot_poses(path: str | os.PathLike) -> RobotPoses:
    """Read poses.csv (see module docstring). Raises FormatError (file:line) for a missing
    column, a non-number, a repeated image or a non-unit quaternion."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "robot poses file not found")
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    rows = [(i + 1, r) for i, r in enumerate(rows) if r and any(c.strip() for c in r)]
    if not rows:
        raise FormatError(path, None, f"empty; expected a header {','.join(COLUMNS)}")
    header = [c.strip().lower() for c in rows[0][1]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise FormatError(path, rows[0][0], f"missing column(s) {', '.join(missing)}; the header must "
                                            f"name {','.join(COLUMNS)} (base_from_gripper, metres)",
                          token=",".join(rows[0][1]))
    col = {c: header.index(c) for c in COLUMNS}
    names, q, t, where, seen = [], [], [], [], {}
    for line, r in rows[1:]:
        if len(r) < len(header):
            raise FormatError(path, line, f"expected {len(header)} values, got {len(r)}", token=",".join(r))
        name = r[col["image"]].strip()
        try:
            vals = [float(r[col[c]]) for c in COLUMNS[1:]]
        except ValueError:
            bad = next(r[col[c]] for c in COLUMNS[1:] if not _is_float(r[col[c]]))
            raise FormatError(path, line, f"image {name!r}: not a number", token=bad) from None
        if not np.all(np.isfinite(vals)):
            raise FormatError(path, line, f"image {name!r}: NaN/inf in the pose", token=",".join(r))
        if name in seen:
            raise FormatError(path, line, f"image {name!r} repeats line {seen[name]}; one pose per image")
        seen[name] = line
        qn = np.linalg.norm(vals[:4])
        if abs(qn - 1.0) > QUAT_NORM_TOL:
            raise FormatError(path, line, f"image {name!r}: the rotation is not orthonormal (|q| = "
                                          f"{qn:.6g}, not 1); write a unit quaternion qw,qx,qy,qz")
        names.append(name)
        q.append(np.asarray(vals[:4]) / qn)
        t.append(vals[4:])
        where.append(f"{path}:{line}")
    if not names:
        raise FormatError(path, None, "no poses after the header")
    return RobotPoses(names, quat_to_matrix(np.array(q)), np.array(t, np.float64), where)


def _is_float(s) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def as_robot_poses(robot_poses, names=None) -> RobotPoses:
    """A RobotPoses from a RobotPoses, a path (poses.csv), 4x4 matrices (n, 4, 4) or a pair
    (rotation (n, 3, 3) or quaternions (n, 4), translation (n, 3)); checks orthonormality."""
    if isinstance(robot_poses, RobotPoses):
        return robot_poses
    if isinstance(robot_poses, (str, os.PathLike)):
        return read_robot_poses(robot_poses)
    if isinstance(robot_poses, tuple) and len(robot_poses) == 2:
        rot, t = (np.asarray(a, np.float64) for a in robot_poses)
    else:
        T = np.asarray(robot_poses, np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"robot_poses must be (n, 4, 4) base_from_gripper matrices, a "
                             f"(rotation, translation) pair or a poses.csv path, got shape {T.shape}.")
        rot, t = T[:, :3, :3], T[:, :3, 3]
    n = len(rot)
    names = [f"station{i:03d}" for i in range(n)] if names is None else list(names)
    where = [f"robot_poses[{i}]" for i in range(n)]
    if rot.ndim == 2 and rot.shape[1] == 4:
        qn = np.linalg.norm(rot, axis=1)
        bad = np.flatnonzero(np.abs(qn - 1) > QUAT_NORM_TOL)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{where[i]} (image {names[i]!r}): the rotation is not orthonormal "
                             f"(|q| = {qn[i]:.6g}); pass unit quaternions.")
        rot = quat_to_matrix(rot / qn[:, None])
    if rot.shape != (n, 3, 3) or t.shape != (n, 3) or len(names) != n:
        raise ValueError(f"robot_poses: rotation {rot.shape}, translation {t.shape} and {len(names)} "
                         f"names do not describe the same n stations ((n, 3, 3), (n, 3)).")
    err = np.max(np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)), axis=(1, 2))
    det = np.linalg.det(rot)
    bad = np.flatnonzero((err > ORTHO_TOL) | (det < 0) | ~np.isfinite(err))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{where[i]} (image {names[i]!r}): the rotation is not orthonormal "
                         f"(max |R^T R - I| = {err[i]:.3g}, det {det[i]:.6g}); pass rotation "
                         f"matrices (orthonormalise them, e.g. by SVD).")
    if not np.all(np.isfinite(t)):
        raise ValueError("robot_poses: translations contain NaN/inf.")
    return RobotPoses(names, rot, t, where)


def check_units(poses: RobotPoses, cam_translation: np.ndarray | None = None, eye_to_hand=False):
    """Refuse millimetres: stations beyond MAX_REACH_M, or a robot motion scale UNIT_RATIO times
    the board views' (cam_translation: cam_from_board translations (n, 3) of the stations)."""
    reach = np.linalg.norm(poses.translation, axis=1)
    i = int(np.argmax(reach))
    if reach[i] > MAX_REACH_M:
        raise ValueError(f"{poses.where[i]} (image {poses.names[i]!r}): the gripper is {reach[i]:.4g} from "
                         f"the base, more than a robot reaches in metres ({MAX_REACH_M:g} m): the "
                         f"translations look like millimetres; divide them by 1000 (poses are in metres).")
    if cam_translation is None or len(poses.names) < 2:
        return
    # motion scale: median distance of the stations from their mean, robot vs camera (eye in
    # hand: camera centres in the board frame; eye to hand: board origins in the camera frame)
    robot = _spread(poses.translation)
    cam = _spread(cam_translation)
    if robot > 0 and cam > 0:
        ratio = robot / cam
        if ratio > UNIT_RATIO or ratio < 1 / UNIT_RATIO:
            raise ValueError(f"robot poses: the gripper moves {robot:.4g} between stations but the camera "
                             f"(from the board views) {cam:.4g}, a ratio of {ratio:.3g}: robot "
                             f"translations and board points are in different units (mm vs m); give "
                             f"both in metres.")


def _spread(p) -> float:
    return float(np.median(np.linalg.norm(p - p.mean(0), axis=1)))


def check_rotation_axes(rotation: np.ndarray, names, where="robot poses") -> None:
    """Refuse a degenerate set of stations: fewer than 3, or relative rotations (gripper
    motion between stations) about a single axis."""
    n = len(rotation)
    if n < 3:
        raise ValueError(f"{where}: hand-eye calibration is degenerate with {n} station(s); it needs at "
                         f"least 3 stations whose rotations turn about distinct axes.")
    axes = []
    for i in range(n):
        for j in range(i + 1, n):
            w = _log(rotation[i].T @ rotation[j])
            a = np.linalg.norm(w)
            if np.degrees(a) > MIN_ROTATION_DEG:
                axes.append(w / a)
    if len(axes) >= 2:
        s = np.linalg.svd(np.array(axes), compute_uv=False)
        if s[1] / s[0] > np.sin(np.radians(MIN_AXIS_ANGLE_DEG)) / np.sqrt(len(axes)):
            return
    raise ValueError(f"{where}: hand-eye calibration is degenerate: the {n} stations' relative "
                     f"rotations turn about {'no' if not axes else 'one'} axis (rotations under "
                     f"{MIN_ROTATION_DEG:g} deg carry no axis), so X's rotation about it and its "
                     f"translation along it are undetermined; add stations rotated about a second, "
                     f"different axis (at least 3 stations with distinct rotation axes).")


def _log(R) -> np.ndarray:
    """Axis-angle (3,) of one rotation matrix (numpy)."""
    import cv2

    return cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()
