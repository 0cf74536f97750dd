"""Read and write "Bundle Adjustment in the Large" (BAL) problems, `.txt` or `.txt.bz2`.

Format (Agarwal, Snavely, Seitz, Szeliski, ECCV 2010; grail.cs.washington.edu/projects/bal)::

    <num_cameras> <num_points> <num_observations>
    <camera_index> <point_index> <x> <y>          num_observations lines
    <camera: r (3, angle-axis), t (3), f, k1, k2>  9 values per camera
    <point: X, Y, Z>                               3 values per point

Values after the observations may be spread over lines in any way (the BAL files put one per
line). Camera i maps a world point X to P = R(r_i) X + t_i; the camera looks down **-z**
(in front when P_z < 0) and pixel = f (1 + k1 |p|^2 + k2 |p|^4) p with p = -P[:2] / P_z,
origin at the image centre, y up: the "BAL" model of `jaxcal.camera.bal`.

In jaxcal every BAL camera is one image with its own intrinsic group (image_camera = arange),
intrinsics (f, k1, k2), cam_from_world rotation as ``quat_wxyz`` and translation t.
"""

from __future__ import annotations

import bz2
import os
from pathlib import Path

import numpy as np

from .._fileio import atomic_write_bytes

from ._errors import FormatError

_CAMERA_FIELDS = ("r0", "r1", "r2", "t0", "t1", "t2", "f", "k1", "k2")


def read_bal(path: str | os.PathLike, *, points_behind: str = "error"):
    """Read a BAL problem file (``.txt``, or ``.bz2`` compressed) into a BundleProblem.

    Args:
        path: the file. A name ending in ``.bz2`` is decompressed.
        points_behind: what to do with points behind every camera observing them at the start
            (P_z >= 0 in all their cameras): "error" (FormatError naming the first one),
            "drop" (remove them and their observations; ``meta["dropped_points"]`` lists their
            file indices) or "keep". Note that the Snavely projection is unchanged by P -> -P,
            so such points still reproject "well" in Ceres/scipy; real BAL files contain a few.

    Returns:
        `jaxcal.ba.BundleProblem` with model "BAL", one intrinsic group per camera
        (intrinsics (n_cam, 3) = f, k1, k2), ``quat_wxyz``/``translation`` cam_from_world,
        points (n_pt, 3), obs_pixels (n_obs, 2) in BAL pixels (origin at the image centre,
        y up), obs_sigma_px None (1 px). ``meta`` records the source path and the file's
        angle-axis vectors, so an unchanged problem is written back bit for bit.

    Raises:
        FormatError: malformed or truncated file, indices out of range, non-finite values,
            an empty problem, or (points_behind="error") a point behind all its cameras; the
            message names the file, the line and the offending token.
        RuntimeError: JAX is not in 64-bit mode (see `jaxcal.require_x64`).
    """
    path = Path(path)
    lines = _read_lines(path)
    nonblank = [i for i, line in enumerate(lines) if line.strip()]
    if not nonblank:
        raise FormatError(path, 1, "empty file: expected a header 'num_cameras num_points num_observations'")
    n_cam, n_pt, n_obs = _read_header(path, lines, nonblank[0])
    obs_rows, obs_lines, obs_image, obs_point, obs_pixels = _read_observations(
        path, lines, nonblank[1 : 1 + n_obs], n_cam, n_pt, n_obs)
    cams, points, pt_line = _read_parameters(path, lines, nonblank[1 + n_obs :], n_cam, n_pt)
    nonfinite = np.argwhere(~np.isfinite(obs_pixels))
    if len(nonfinite):
        k = int(nonfinite[0][0])
        raise FormatError(path, obs_rows[k] + 1, f"observation {k} pixel is not finite", obs_lines[k].strip())

    problem = problem_from_bal_arrays(cams, points, obs_image, obs_point, obs_pixels)
    if points_behind not in ("error", "drop", "keep"):
        raise ValueError(f"read_bal(points_behind={points_behind!r}) must be 'error', 'drop' or 'keep'.")
    meta = dict(problem.meta, source=str(path))
    if points_behind != "keep":
        points, obs_image, obs_point, obs_pixels = _points_behind(
            path, problem, points, obs_image, obs_point, obs_pixels, pt_line, points_behind, meta)
    return problem.replace(points=np.ascontiguousarray(points), obs_pixels=obs_pixels, obs_image=obs_image,
                           obs_point=obs_point, meta=meta)


def _read_header(path: Path, lines: list[str], h: int) -> tuple[int, int, int]:
    """(num_cameras, num_points, num_observations) from the header on line index `h`."""
    header = lines[h].split()
    if len(header) != 3:
        raise FormatError(path, h + 1, f"expected a header of 3 integers 'num_cameras num_points "
                          f"num_observations', got {len(header)} values", lines[h].strip())
    counts = []
    for name, tok in zip(("num_cameras", "num_points", "num_observations"), header):
        try:
            value = int(tok)
        except ValueError:
            raise FormatError(path, h + 1, f"header {name} must be a non-negative integer", tok) from None
        if value < 0:
            raise FormatError(path, h + 1, f"header {name} must be a non-negative integer", tok)
        counts.append(value)
    n_cam, n_pt, n_obs = counts
    if n_cam == 0 or n_pt == 0 or n_obs == 0:
        raise FormatError(path, h + 1, f"empty problem: {n_cam} cameras, {n_pt} points, "
                          f"{n_obs} observations; nothing to adjust", lines[h].strip())
    return n_cam, n_pt, n_obs


def _read_observations(path: Path, lines: list[str], obs_rows: list[int], n_cam: int, n_pt: int,
                       n_obs: int):
    """The observation block: n_obs lines of exactly 4 tokens at line indices `obs_rows`.

    Returns (obs_rows, their lines, camera index (n_obs,), point index (n_obs,), pixels
    (n_obs, 2) in BAL pixels); indices are checked against the header's counts.
    """
    obs_lines = [lines[i] for i in obs_rows]
    num_tok = np.fromiter((len(s.split()) for s in obs_lines), dtype=np.int64, count=len(obs_lines))
    bad = np.flatnonzero(num_tok != 4)
    if bad.size:
        k = int(bad[0])
        raise FormatError(path, obs_rows[k] + 1, f"observation {k} of {n_obs} (the header promises {n_obs}): "
                          f"expected 4 values 'camera_index point_index x y', got {num_tok[k]}",
                          obs_lines[k].strip())
    if len(obs_rows) < n_obs:
        raise FormatError(path, len(lines), f"file ends after {len(obs_rows)} of {n_obs} observations "
                          f"(truncated file?)")
    tokens = " ".join(obs_lines).split()
    tok_line = np.repeat(np.asarray(obs_rows, dtype=np.int64) + 1, 4)
    obs_image = _parse_ints(path, tokens[0::4], tok_line[0::4], "camera index")
    obs_point = _parse_ints(path, tokens[1::4], tok_line[1::4], "point index")
    obs_xy = _parse_floats(path, tokens[2::4] + tokens[3::4], np.concatenate([tok_line[2::4], tok_line[3::4]]),
                           "observation pixel")
    obs_pixels = np.stack([obs_xy[:n_obs], obs_xy[n_obs:]], axis=1)
    for idx, n, what in ((obs_image, n_cam, "camera"), (obs_point, n_pt, "point")):
        out = np.flatnonzero((idx < 0) | (idx >= n))
        if out.size:
            k = int(out[0])
            raise FormatError(path, int(tok_line[4 * k]), f"{what} index {idx[k]} out of range: the header "
                              f"declares {n} {what}s (valid 0..{n - 1}); {out.size} observations are affected",
                              obs_lines[k].strip())
    return obs_rows, obs_lines, obs_image, obs_point, obs_pixels


def _read_parameters(path: Path, lines: list[str], rest_rows: list[int], n_cam: int, n_pt: int):
    """The parameter block after the observations: 9 values per camera, then 3 per point, in any
    line layout. Returns cameras (n_cam, 9) (`_CAMERA_FIELDS`), points (n_pt, 3) and each point
    value's 1-based line (n_pt, 3)."""
    rest_lines = [lines[i] for i in rest_rows]
    per_line = np.fromiter((len(s.split()) for s in rest_lines), dtype=np.int64, count=len(rest_lines))
    tokens = " ".join(rest_lines).split()
    tok_line = np.repeat(np.asarray(rest_rows, dtype=np.int64) + 1, per_line)
    want = 9 * n_cam + 3 * n_pt
    if len(tokens) < want:
        got_cam = min(len(tokens), 9 * n_cam) // 9
        raise FormatError(path, len(lines), f"truncated file: expected {want} parameter values after the "
                          f"observations (9 x {n_cam} cameras + 3 x {n_pt} points), found {len(tokens)} "
                          f"({got_cam} complete cameras)")
    if len(tokens) > want:
        raise FormatError(path, int(tok_line[want]), f"unexpected value after the last point: the header "
                          f"declares {n_cam} cameras and {n_pt} points ({want} values), found {len(tokens)}",
                          tokens[want])
    values = _parse_floats(path, tokens, tok_line, "parameter value")
    cams = values[: 9 * n_cam].reshape(n_cam, 9)
    points = values[9 * n_cam :].reshape(n_pt, 3)
    cam_line = tok_line[: 9 * n_cam].reshape(n_cam, 9)
    pt_line = tok_line[9 * n_cam :].reshape(n_pt, 3)
    for arr, lns, what, fields, offset in ((cams, cam_line, "camera", _CAMERA_FIELDS, 0),
                                           (points, pt_line, "point", "XYZ", 9 * n_cam)):
        nonfinite = np.argwhere(~np.isfinite(arr))
        if len(nonfinite):
            i, j = (int(v) for v in nonfinite[0])
            raise FormatError(path, int(lns[i, j]), f"{what} {i} value {fields[j]!r} is not finite",
                              tokens[offset + arr.shape[1] * i + j])
    return cams, points, pt_line


def _points_behind(path: Path, problem, points, obs_image, obs_point, obs_pixels, pt_line,
                   points_behind: str, meta: dict):
    """Points behind every camera observing them at the start: dropped with their observations
    (`points_behind="drop"`, recorded in `meta`, which is updated in place) or a FormatError.
    Returns (points, obs_image, obs_point, obs_pixels), unchanged when there are none."""
    from ..geometry import so3_np

    n_pt = len(points)
    quat_wxyz, translation = problem.quat_wxyz, problem.translation
    p_cam = so3_np.quat_rotate(quat_wxyz[obs_image], points[obs_point]) + translation[obs_image]
    in_front = p_cam[:, 2] < 0.0  # BAL cameras look down -z
    n_seen = np.bincount(obs_point, minlength=n_pt)
    n_front = np.bincount(obs_point, weights=in_front, minlength=n_pt)
    behind = np.flatnonzero((n_seen > 0) & (n_front == 0))
    if behind.size and points_behind == "drop":
        keep = np.ones(n_pt, dtype=bool)
        keep[behind] = False
        new_index = np.cumsum(keep) - 1
        obs_keep = keep[obs_point]
        obs_image, obs_pixels = obs_image[obs_keep], obs_pixels[obs_keep]
        obs_point = new_index[obs_point[obs_keep]]
        points = points[keep]
        meta["dropped_points"] = behind
        meta["dropped_observations"] = int((~obs_keep).sum())
        if len(obs_point) == 0:
            raise FormatError(path, None, "empty problem: every point is behind all its cameras")
    elif behind.size:
        j = int(behind[0])
        raise FormatError(path, int(pt_line[j, 0]), f"point {j} is behind all {n_seen[j]} cameras observing it "
                          f"at the start (BAL cameras look down -z: in front means z < 0 in the camera "
                          f"frame); {behind.size} points are affected; fix or remove them "
                          f"(read_bal(..., points_behind='drop'), jaxcal adjust --points-behind drop)",
                          " ".join(repr(float(v)) for v in points[j]))
    return points, obs_image, obs_point, obs_pixels


def problem_from_bal_arrays(cameras, points, camera_index, point_index, pixels):
    """BundleProblem (model "BAL") from BAL arrays, without any file.

    Args:
        cameras: (n_cam, 9) angle-axis r (rad), translation t, f (px), k1, k2 per camera.
        points: (n_pt, 3) world points. camera_index, point_index: (n_obs,) ints.
        pixels: (n_obs, 2) observed BAL pixels (origin at the image centre, y up).
    """
    from ..runtime.x64 import require_x64
    from ..model.problem import BundleProblem
    from ..geometry import so3_np

    require_x64()
    cameras = np.asarray(cameras, dtype=np.float64)
    angle_axis = np.ascontiguousarray(cameras[:, 0:3])
    quat_wxyz = so3_np.quat_from_axis_angle(angle_axis)
    return BundleProblem(
        model="BAL",
        intrinsics=np.ascontiguousarray(cameras[:, 6:9]),
        image_camera=np.arange(len(cameras), dtype=np.int64),
        quat_wxyz=quat_wxyz,
        translation=np.ascontiguousarray(cameras[:, 3:6]),
        points=np.ascontiguousarray(points, dtype=np.float64),
        obs_pixels=np.ascontiguousarray(pixels, dtype=np.float64),
        obs_image=np.asarray(camera_index, dtype=np.int64),
        obs_point=np.asarray(point_index, dtype=np.int64),
        meta={"format": "BAL", "bal_angle_axis": angle_axis, "bal_quat_wxyz": quat_wxyz.copy()},
    )


def bal_arrays_from_problem(problem) -> dict:
    """The inverse of `problem_from_bal_arrays`: dict of cameras (n_img, 9), points,
    camera_index, point_index, pixels (see `write_bal` for how rotations are converted)."""
    from ..geometry import so3_np

    if problem.model != "BAL":
        raise ValueError(f"BAL files hold the 'BAL' (Snavely) camera model only, got "
                         f"model {problem.model!r}; write this problem in its own format instead.")
    quat = np.asarray(problem.quat_wxyz, dtype=np.float64)
    angle_axis = so3_np.axis_angle_from_quat(quat)
    aa0, q0 = problem.meta.get("bal_angle_axis"), problem.meta.get("bal_quat_wxyz")
    if aa0 is not None and q0 is not None and np.shape(q0) == quat.shape:
        same = np.all(np.asarray(q0) == quat, axis=1)
        angle_axis[same] = np.asarray(aa0)[same]
    intr = np.asarray(problem.intrinsics, dtype=np.float64)[np.asarray(problem.image_camera)]
    cams = np.concatenate([angle_axis, np.asarray(problem.translation, dtype=np.float64), intr], axis=1)
    return {"cameras": cams, "points": np.asarray(problem.points, dtype=np.float64),
            "camera_index": np.asarray(problem.obs_image), "point_index": np.asarray(problem.obs_point),
            "pixels": np.asarray(problem.obs_pixels, dtype=np.float64)}


def write_bal(path: str | os.PathLike, problem) -> None:
    """Write `problem` (model "BAL") as a BAL file, atomically; ``.bz2`` names are compressed.

    Floats are written with repr precision, so reading the file back gives the same float64
    values. Rotations are written as angle-axis (from ``quat_wxyz``); images whose quaternion
    is bitwise the one `read_bal` derived keep the file's original angle-axis vector, so a
    read -> write -> read round trip is exact. Shared intrinsic groups are written once per
    camera (BAL has per-camera intrinsics); observation sigmas are not representable and dropped.

    Raises:
        ValueError: the problem's model is not "BAL".
    """
    arrays = bal_arrays_from_problem(problem)
    cams = arrays["cameras"]
    n_img, n_pt, n_obs = problem.num_images, problem.num_points, problem.num_observations
    out = [f"{n_img} {n_pt} {n_obs}\n"]
    px = np.asarray(problem.obs_pixels, dtype=np.float64).tolist()
    out.extend(f"{c} {p} {x!r} {y!r}\n" for c, p, (x, y) in
               zip(np.asarray(problem.obs_image).tolist(), np.asarray(problem.obs_point).tolist(), px))
    out.extend(f"{v!r}\n" for v in cams.ravel().tolist())
    out.extend(f"{v!r}\n" for v in np.asarray(problem.points, dtype=np.float64).ravel().tolist())
    data = "".join(out).encode()
    path = Path(path)
    if path.name.endswith(".bz2"):
        data = bz2.compress(data, 9)
    atomic_write_bytes(path, data)


# ----------------------------------------------------------------------------- helpers


def _read_lines(path: Path) -> list[str]:
    if not path.exists():
        raise FileNotFoundError(f"BAL file {path} does not exist.")
    if path.is_dir():
        raise FormatError(path, None, "is a directory, expected a BAL .txt or .txt.bz2 file")
    try:
        if path.name.endswith(".bz2"):
            with bz2.open(path, "rt", encoding="ascii") as f:
                return f.read().splitlines()
        with open(path, encoding="ascii") as f:
            return f.read().splitlines()
    except (OSError, EOFError) as e:  # bz2 raises OSError("Invalid data stream") on bad data
        raise FormatError(path, None, f"cannot decompress/read the file: {e}") from None
    except UnicodeDecodeError as e:
        raise FormatError(path, None, f"not a text BAL file (byte {e.start} is not ASCII)") from None


def _parse_floats(path, tokens, token_line, what) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        for tok, line in zip(tokens, token_line):
            try:
                float(tok)
            except ValueError:
                raise FormatError(path, int(line), f"{what} is not a number", tok) from None
        raise  # pragma: no cover - numpy and float() disagree


def _parse_ints(path, tokens, token_line, what) -> np.ndarray:
    try:
        return np.array(tokens).astype(np.int64)
    except ValueError:
        for tok, line in zip(tokens, token_line):
            try:
                int(tok)
            except ValueError:
                raise FormatError(path, int(line), f"{what} must be an integer", tok) from None
        raise  # pragma: no cover


