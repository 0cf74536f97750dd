"""Planned board poses of a calibration session: the pose pattern of the calibration guide, the
candidates for the next-best pose, a poses CSV, and moving a pose until the whole board is in view.

Poses are cam_from_board (p_cam = R p_board + t, metres), given by the pixel the board centre
is seen at, the distance along that ray, tilts about the board's x and y axes and a roll (deg)
(`jaxcal.design.calibration_plan`).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..calib.checkerboard import Board
from ..camera import get_model, img_from_cam

EDGE_MARGIN_FRACTION = 0.02


@dataclasses.dataclass(frozen=True)
class PlannedPose:
    """One planned view: board centre seen at pixel (u, v), `distance_m` along that ray, board
    tilted by `tilt_x_deg`, `tilt_y_deg` about its own axes and rolled by `roll_deg`."""

    label: str
    u: float
    v: float
    distance_m: float
    tilt_x_deg: float = 0.0
    tilt_y_deg: float = 0.0
    roll_deg: float = 0.0



@functools.partial(jax.jit, static_argnums=0)
def _project_all(model, params, rotation, translation, points):
    pc = jnp.einsum("vij,pj->vpi", rotation, points) + translation[:, None, :]
    uv, _ = img_from_cam(model, params, pc)
    return uv



def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _ray(model, params, u: float, v: float) -> np.ndarray:
    from ..calib._refine import unproject

    r = unproject(model, params, np.array([[u, v]]))[0]
    r = np.append(r, 1.0) if r.shape[0] == 2 else r
    return r / np.linalg.norm(r)


def pose_matrix(model, params, board: Board, pose: PlannedPose) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) cam_from_board of a planned pose."""
    obj = board.object_points()
    centre = 0.5 * (obj.min(0) + obj.max(0))
    z = _ray(model, params, pose.u, pose.v)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    base = np.stack([x, np.cross(z, x), z], 1)  # board z along the viewing ray
    R = (base @ _rot(0, math.radians(pose.tilt_x_deg)) @ _rot(1, math.radians(pose.tilt_y_deg))
         @ _rot(2, math.radians(pose.roll_deg)))
    return R, pose.distance_m * z - R @ centre


def in_view(model, params, width, height, board, R, t, margin_px: float | None = None) -> bool:
    """All board points in front of the camera and inside the frame (with a margin)."""
    m = get_model(model)
    margin = EDGE_MARGIN_FRACTION * min(width, height) if margin_px is None else margin_px
    obj = board.object_points()
    pc = obj @ R.T + t
    if np.any(pc[:, 2] <= 0):
        return False
    uv = np.asarray(_project_all(m, jnp.asarray(params), jnp.asarray(R[None]), jnp.asarray(t[None]),
                                 jnp.asarray(obj)))[0]
    return bool(np.all(np.isfinite(uv)) and np.all(uv >= margin) and np.all(uv[:, 0] <= width - 1 - margin)
                and np.all(uv[:, 1] <= height - 1 - margin))


def _poses_batch(model, params, board, poses: list[PlannedPose]):
    """pose_matrix for many poses: rays unprojected in one call. (R (n, 3, 3), t (n, 3))."""
    from ..calib._refine import unproject

    obj = board.object_points()
    centre = 0.5 * (obj.min(0) + obj.max(0))
    rays = unproject(model, params, np.array([[p.u, p.v] for p in poses]))
    rays = np.concatenate([rays, np.ones((len(rays), 1))], 1) if rays.shape[1] == 2 else rays
    rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    Rs, ts = [], []
    for p, z in zip(poses, rays):
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        base = np.stack([x, np.cross(z, x), z], 1)
        R = (base @ _rot(0, math.radians(p.tilt_x_deg)) @ _rot(1, math.radians(p.tilt_y_deg))
             @ _rot(2, math.radians(p.roll_deg)))
        Rs.append(R)
        ts.append(p.distance_m * z - R @ centre)
    return np.array(Rs), np.array(ts)


def _in_view_batch(model, params, width, height, board, R, t) -> np.ndarray:
    """in_view for a batch of poses (n,) bool."""
    margin = EDGE_MARGIN_FRACTION * min(width, height)
    obj = board.object_points()
    pc = np.einsum("vij,pj->vpi", R, obj) + t[:, None, :]
    uv = np.asarray(_project_all(get_model(model), jnp.asarray(params), jnp.asarray(R), jnp.asarray(t),
                                 jnp.asarray(obj)))
    ok = np.all(pc[..., 2] > 0, 1) & np.all(np.isfinite(uv), (1, 2))
    ok &= np.all((uv[..., 0] >= margin) & (uv[..., 1] >= margin) & (uv[..., 0] <= width - 1 - margin)
                 & (uv[..., 1] <= height - 1 - margin), 1)
    return ok


def place(model, params, width, height, board, pose: PlannedPose, *, max_distance_factor: float = 3.0):
    """The pose moved towards the frame centre (in tenths of the way), then 10 % further away
    at a time (up to `max_distance_factor`), until the whole board is in view: (pose, R, t),
    or None if it never fits."""
    cx, cy = (width - 1) / 2, (height - 1) / 2
    d = pose.distance_m
    while d <= pose.distance_m * max_distance_factor + 1e-12:
        steps = [dataclasses.replace(pose, u=cx + s * (pose.u - cx), v=cy + s * (pose.v - cy), distance_m=d)
                 for s in np.linspace(1.0, 0.0, 11)]
        R, t = _poses_batch(model, params, board, steps)
        ok = np.flatnonzero(_in_view_batch(model, params, width, height, board, R, t))
        if ok.size:
            return steps[ok[0]], R[ok[0]], t[ok[0]]
        d *= 1.1
    return None


def default_poses(width: int, height: int, distance: tuple[float, float], *, tilt_deg: float = 40.0,
                  corner_tilt_deg: float = 30.0) -> list[PlannedPose]:
    """The guide's pattern: near and far, each with the frame centre frontal and tilted +/-
    `tilt_deg` about the board's x and y axes, and the four frame corners tilted
    `corner_tilt_deg` about both axes; far also the four edge midpoints (22 poses; 13 with
    one distance). Positions are aims: `place` pulls a pose in until the board is in view."""
    near, far = distance
    cx, cy = (width - 1) / 2, (height - 1) / 2
    ax, ay = 0.42 * width, 0.42 * height
    out = []
    dists = [("near", near), ("far", far)] if far > near else [("", near)]
    for tag, d in dists:
        pre = f"{tag}-" if tag else ""
        out.append(PlannedPose(f"{pre}centre", cx, cy, d))
        for lab, tx, ty in (("tilt+x", tilt_deg, 0), ("tilt-x", -tilt_deg, 0), ("tilt+y", 0, tilt_deg),
                            ("tilt-y", 0, -tilt_deg)):
            out.append(PlannedPose(f"{pre}centre-{lab}", cx, cy, d, tx, ty))
        for lab, sx, sy in (("top-left", -1, -1), ("top-right", 1, -1), ("bottom-left", -1, 1),
                            ("bottom-right", 1, 1)):
            # turned to face the frame centre: the far side of the board leans towards the lens
            out.append(PlannedPose(f"{pre}{lab}", cx + sx * ax, cy + sy * ay, d,
                                   -sy * corner_tilt_deg, sx * corner_tilt_deg))
        if tag != "near":
            for lab, sx, sy in (("left", -1, 0), ("right", 1, 0), ("top", 0, -1), ("bottom", 0, 1)):
                out.append(PlannedPose(f"{pre}{lab}", cx + sx * ax, cy + sy * ay, d,
                                       -sy * corner_tilt_deg, sx * corner_tilt_deg))
    return out


def candidate_poses(width: int, height: int, distance: tuple[float, float],
                    tilt_deg: float = 35.0) -> list[PlannedPose]:
    """Candidates for the next-best pose: a 3x3 grid of the frame x (near, mid, far) x
    (frontal, +/- tilt about x, +/- tilt about y)."""
    near, far = distance
    out = []
    for d in sorted({near, 0.5 * (near + far), far}):
        for gy, fy in enumerate((-0.4, 0.0, 0.4)):
            for gx, fx in enumerate((-0.4, 0.0, 0.4)):
                for lab, tx, ty in (("frontal", 0, 0), ("tilt+x", tilt_deg, 0), ("tilt-x", -tilt_deg, 0),
                                    ("tilt+y", 0, tilt_deg), ("tilt-y", 0, -tilt_deg)):
                    out.append(PlannedPose(f"d{d:g}-g{gx}{gy}-{lab}", (width - 1) / 2 + fx * width,
                                           (height - 1) / 2 + fy * height, d, tx, ty))
    return out


def read_poses(path: str | Path) -> list[PlannedPose]:
    """A poses CSV: header `label,u_px,v_px,distance_m,tilt_x_deg,tilt_y_deg[,roll_deg]`.
    ValueError naming the file and line otherwise."""
    path = Path(path)
    need = ("u_px", "v_px", "distance_m", "tilt_x_deg", "tilt_y_deg")
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
            header = rows[0].keys() if rows else []
    except OSError as e:
        raise ValueError(f"--poses {path}: cannot read ({e.strerror or e}).") from None
    missing = [k for k in need if k not in header]
    if not rows or missing:
        raise ValueError(f"--poses {path}: needs a header line with label,{','.join(need)}[,roll_deg] "
                         f"and at least one row" + (f" (missing {', '.join(missing)})" if rows else "")
                         + ".")
    out = []
    for i, r in enumerate(rows, start=2):
        try:
            vals = [float(r[k]) for k in need] + [float(r.get("roll_deg") or 0.0)]
        except (TypeError, ValueError):
            raise ValueError(f"--poses {path}:{i}: expected numbers for {', '.join(need)}, got "
                             f"{[r.get(k) for k in need]}.") from None
        if not all(math.isfinite(v) for v in vals) or vals[2] <= 0:
            raise ValueError(f"--poses {path}:{i}: distance_m must be positive and all values finite.")
        out.append(PlannedPose(r.get("label") or f"pose{i - 1}", *vals))
    return out
