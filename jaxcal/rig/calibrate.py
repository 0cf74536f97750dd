"""Stereo / multi-camera rig calibration from a planar target.

Pipeline (`calibrate_rig`): detect the board per camera (`jaxcal.calib.checkerboard`), pair
images into frames (sorted file order, or a pairs table), calibrate each camera alone
(`jaxcal.calib.calibrate.calibrate_views`: initial intrinsics and per-view cam_from_board),
initial extrinsics from the median relative pose over the frames two cameras share (chained
from the reference through the frame graph), then ONE joint adjustment of intrinsics and
extrinsics with the rig term (`jaxcal.rig.adjust.adjust_rig`).

Conventions
* Pixels, intrinsics: OpenCV's (centre of the top-left pixel at (0, 0)).
* The first camera is the rig reference: sensor_from_rig = identity. For a pair, camera 2's
  sensor_from_rig is OpenCV's (R, T): x2 = R x1 + T.
* A frame seen by one camera only adds to that camera's intrinsics (its rig_from_board is
  free, so it carries no information on the extrinsics) and is listed in `skipped_frames`.
* RMS values: sqrt(sum |r|^2 / n_points) over 2-D points (OpenCV's convention).
"""

from __future__ import annotations

import csv
import dataclasses
from collections import deque
from pathlib import Path

import numpy as np

from ..runtime.x64 import require_x64
from ..camera import get_model
from .adjust import RigObservations, RigSolution, adjust_rig
# the checks of a calibrated rig live in their own module; their public names stay importable here
from .checks import epipolar_distances as epipolar_distances
from .checks import essential as essential
from .checks import fundamental as fundamental
from .checks import holdout_check as holdout_check
from .checks import ranging_check as ranging_check
from .checks import triangulate_pair as triangulate_pair


@dataclasses.dataclass
class RigCalibration:
    """A calibrated rig with its evidence (see module docstring for conventions)."""

    names: list[str]
    model: str
    sizes: list[tuple[int, int]]
    solution: RigSolution
    mono: list  # CalibrationResult per camera (initial values)
    frames: list[dict]  # per frame: {camera name: image name}
    frames_used: list[int]  # frames seen by >= 2 cameras (extrinsics)
    skipped_frames: list[dict]  # [{frame, images, reason}]
    obs: RigObservations
    point_ids: np.ndarray
    board: object
    fix_intrinsics: object
    camera_rms_px: list[float]
    epipolar: dict  # camera index -> distances (px) to the epipolar line in that camera
    ranging: dict
    holdout: dict = dataclasses.field(default_factory=dict)  # validation on frames not adjusted

    @property
    def rms_px(self) -> float:
        return self.solution.rms_px

    def sensor_from_rig(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        return self.solution.sensor_from_rig_R[c], self.solution.sensor_from_rig_t[c]

    @property
    def epipolar_rms_px(self) -> float:
        d = np.concatenate([np.asarray(v) for v in self.epipolar.values()] or [np.zeros(0)])
        return float(np.sqrt(np.mean(d * d))) if d.size else float("nan")

    @property
    def baseline_m(self) -> float:
        """Distance of camera 1's centre from the reference's (m); nan for one camera."""
        if len(self.names) < 2:
            return float("nan")
        R, t = self.sensor_from_rig(1)
        return float(np.linalg.norm(R.T @ t))


# ----------------------------------------------------------------------------- pairing


def read_pairs(path, names) -> list[dict]:
    """A pairs CSV: a header row naming the cameras (all of `names`), then one row per frame
    with each camera's image file name (base name; empty: not in that frame)."""
    path = Path(path)
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if any(c.strip() for c in r) and not r[0].startswith("#")]
    if not rows:
        raise ValueError(f"{path}: empty pairs file; give a header row with the camera names "
                         f"({', '.join(names)}) and one row of image names per frame.")
    head = [h.strip() for h in rows[0]]
    missing = [n for n in names if n not in head]
    if missing:
        raise ValueError(f"{path}:1: header {head} lacks camera(s) {missing}; the header names "
                         f"every --camera ({', '.join(names)}).")
    frames = []
    for ln, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise ValueError(f"{path}:{ln}: {len(r)} fields, the header has {len(head)}.")
        frames.append({h: v.strip() for h, v in zip(head, r) if h in names and v.strip()})
    return frames


def pair_frames(image_names: dict, pairs=None) -> list[dict]:
    """Frames as {camera: image name}: image i of every camera is frame i (sorted names;
    counts must agree), or the rows of a pairs table (list of dicts or a CSV path)."""
    names = list(image_names)
    if pairs is None:
        counts = {n: len(v) for n, v in image_names.items()}
        if len(set(counts.values())) > 1:
            desc = ", ".join(f"{n!r} {c}" for n, c in counts.items())
            raise ValueError(f"cameras have different numbers of images ({desc}); frames are paired by "
                             "sorted file name order (image i of every camera is frame i), which needs "
                             "equal counts: remove the extra images or give a pairs file (--pairs "
                             "FILE: a CSV with a header of camera names and one row of image names "
                             "per frame).")
        return [{n: sorted(image_names[n])[i] for n in names} for i in range(counts[names[0]])]
    rows = read_pairs(pairs, names) if isinstance(pairs, (str, Path)) else list(pairs)
    for f, row in enumerate(rows):
        for n, img in row.items():
            if img not in image_names.get(n, ()):
                raise ValueError(f"pairs frame {f} (row {f + 2}): camera {n!r} has no image "
                                 f"{img!r}; its images are {sorted(image_names.get(n, ()))[:4]}...")
    return rows


# ----------------------------------------------------------------------------- extrinsics


def _rotvec(R):
    import cv2

    return cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()


def _rotmat(v):
    import cv2

    return cv2.Rodrigues(np.asarray(v, np.float64).reshape(3, 1))[0]


def median_relative_pose(poses_a, poses_b) -> tuple[np.ndarray, np.ndarray]:
    """b_from_a = median over frames of cam_b_from_board @ inv(cam_a_from_board); rotation as
    the element-wise median of rotation vectors about the first frame's estimate."""
    rels = [(Rb @ Ra.T, tb - Rb @ Ra.T @ ta) for (Ra, ta), (Rb, tb) in zip(poses_a, poses_b)]
    R0 = rels[0][0]
    dv = np.median([_rotvec(R @ R0.T) for R, _ in rels], axis=0)
    return _rotmat(dv) @ R0, np.median([t for _, t in rels], axis=0)


def initial_extrinsics(names, cam_poses: dict, num_frames: int):
    """sensor_from_rig (R (C, 3, 3), t (C, 3)) by a breadth-first walk of the frame graph from
    camera 0; cam_poses[(c, f)] = (R, t) cam_from_board. ValueError naming a camera that
    shares no frame with the others."""
    C = len(names)
    seen_by = [{f for (c, f) in cam_poses if c == cc} for cc in range(C)]
    for c in range(C):
        if C > 1 and not any(seen_by[c] & seen_by[o] for o in range(C) if o != c):
            raise ValueError(f"camera {names[c]!r} shares no frame with any other camera (no "
                             "image in which it and another camera both see the board): its "
                             "extrinsics are undetermined; check the pairing (sorted file "
                             "order or --pairs) or add frames seen together with another camera.")
    Rs = np.tile(np.eye(3), (C, 1, 1))
    ts = np.zeros((C, 3))
    done = {0}
    queue = deque([0])
    while queue:
        p = queue.popleft()
        for c in range(C):
            common = sorted(seen_by[p] & seen_by[c])
            if c in done or not common:
                continue
            R, t = median_relative_pose([cam_poses[(p, f)] for f in common],
                                        [cam_poses[(c, f)] for f in common])
            Rs[c], ts[c] = R @ Rs[p], R @ ts[p] + t
            done.add(c)
            queue.append(c)
    lost = [names[c] for c in range(C) if c not in done]
    if lost:
        raise ValueError(f"camera {lost[0]!r} is not connected to the reference camera "
                         f"{names[0]!r} through shared frames; its extrinsics are undetermined.")
    return Rs, ts


# ----------------------------------------------------------------------------- pipeline


def _detections(name, items, board, detector, log):
    """Detections of one camera from image paths or Detection-like objects."""
    from ..calib.checkerboard import detect_images

    items = list(items)
    if items and isinstance(items[0], (str, Path)):
        paths = sorted(Path(p) for p in items)
        try:
            dets = detect_images(paths, board, detector=detector, log=log)
        except ValueError as e:
            raise ValueError(f"camera {name!r}: {e}") from None
    else:
        dets = list(items)
    sizes = {}
    for d in dets:
        if getattr(d, "found", True) and getattr(d, "width", 0):
            sizes.setdefault((int(d.width), int(d.height)), d.image)
    if len(sizes) > 1:
        (s0, i0), (s1, i1) = list(sizes.items())[:2]
        raise ValueError(f"camera {name!r}: image {i1} is {s1[0]}x{s1[1]} px but {i0} is "
                         f"{s0[0]}x{s0[1]}; one camera has one resolution: remove or resize it.")
    return dets


def _check_shared_frames(names, dets, frames) -> None:
    """ValueError naming a camera that sees the board in no frame together with another
    camera (checked on the detections, before any calibration)."""
    found = {n: {d.image for d in dets[n] if getattr(d, "found", True)} for n in names}
    seen = [{f for f, row in enumerate(frames) if row.get(n) in found[n]} for n in names]
    for c, n in enumerate(names):
        if not any(seen[c] & seen[o] for o in range(len(names)) if o != c):
            raise ValueError(f"camera {n!r} sees the board in no frame together with another camera "
                             f"({len(seen[c])} frames with the board, none shared): its extrinsics are "
                             "undetermined; check the pairing (frames are paired by sorted file name "
                             "order, or by --pairs FILE) or add frames where it and another camera "
                             "both see the board.")


def _align_grid_order(board, names, poses, view_of, Rs, ts, num_frames) -> list[str]:
    """A full chessboard / symmetric grid is detected up to a 180-degree turn (the corner
    order may start at either end), independently per image. Where a camera's view of a
    frame disagrees with the frame's first camera by more than 90 degrees, its ids are
    reversed (id -> N-1-id) and its pose turned to match (cam_from_board' = cam_from_board @
    inv(A, o) with obj[N-1-id] = A obj[id] + o). Edits `poses` and `view_of` in place;
    returns the images changed."""
    if board is None or board.pattern not in ("chessboard", "circles"):
        return []
    obj = board.object_points()
    N = len(obj)
    A = np.diag([-1.0, -1.0, 1.0])
    o = obj[N - 1] - A @ obj[0]
    changed = []
    for f in range(num_frames):
        cams = sorted(c for (c, ff) in poses if ff == f)
        if len(cams) < 2:
            continue
        c0 = cams[0]
        B0 = Rs[c0].T @ poses[(c0, f)][0]
        for c in cams[1:]:
            R, t = poses[(c, f)]
            v = view_of[(c, f)]
            if len(v.point_ids) != N:
                continue
            Bc = Rs[c].T @ R
            angle = np.degrees(np.arccos(np.clip((np.trace(Bc @ B0.T) - 1) / 2, -1, 1)))
            if angle > 90:
                R2, t2 = R @ A, t - R @ A @ o
                poses[(c, f)] = (R2, t2)
                v.point_ids = N - 1 - np.asarray(v.point_ids)
                v.object_points = obj[v.point_ids]
                v.rotation, v.translation = R2, t2
                changed.append(v.image)
    return changed


def calibrate_rig(cameras: dict, board, *, model: str = "OPENCV", fix_intrinsics=False,
                  fix=(), pairs=None, sizes: dict | None = None, engine: str = "auto",
                  detector: str = "classic", baseline_priors=(), holdout: int = 0,
                  log=None) -> RigCalibration:
    """Calibrate a rig of cameras that observe one planar board.

    Args:
        cameras: {name: image paths, or `Detection`-like objects (image, found, pixels,
            point_ids, width, height)}, in rig order; the first camera is the reference.
        board: `jaxcal.calib.Board`.
        model: camera model of every camera (default OPENCV, as cv2.stereoCalibrate).
        fix_intrinsics: hold the mono-calibrated intrinsics in the joint adjustment
            (cv2.CALIB_FIX_INTRINSIC); False refines them jointly.
        fix: parameter names held in the mono and joint calibrations (e.g. ("k3",)).
        pairs: None (image i of every camera is frame i, sorted by name), a CSV path or a list
            of {camera: image name} per frame.
        sizes: {name: (width, height)} for detections without a size.
        engine: the mono calibrations' refinement engine ("auto", "ba", "dense").
        baseline_priors: ((name_a, name_b, distance_m, sigma_m), ...).
        holdout: frames (seen by >= 2 cameras, evenly spaced) left out of the joint adjustment
            and used to validate it (`holdout_check`). The joint adjustment's intrinsics come
            from the other frames only; with `fix_intrinsics` the mono calibrations that saw
            every view are held, so only the extrinsics are validated independently.
    Raises:
        ValueError: mismatched frame counts or names, a camera with fewer than 3 views or no
        frame shared with another camera, images of different sizes within one camera.
    """
    require_x64()
    log = log or (lambda s: None)
    m = get_model(model)
    names = list(cameras)
    if len(names) < 2:
        raise ValueError(f"a rig needs at least 2 cameras, got {len(names)} ({names}).")
    if len(set(names)) != len(names):
        raise ValueError(f"camera names must be distinct, got {names}.")
    dets = {n: _detections(n, cameras[n], board, detector, log) for n in names}
    frames = pair_frames({n: [d.image for d in dets[n]] for n in names}, pairs)
    _check_shared_frames(names, dets, frames)
    mono, size_of = _mono_calibrations(names, dets, board, m.name, fix, sizes, engine, log)
    poses, view_of = _board_poses(names, mono, frames)
    Rs, ts = initial_extrinsics(names, poses, len(frames))
    flipped = _align_grid_order(board, names, poses, view_of, Rs, ts, len(frames))
    if flipped:
        log("board corner order reversed (180-degree grid ambiguity of the detector) to agree with "
            "the other cameras in: " + ", ".join(flipped))
        Rs, ts = initial_extrinsics(names, poses, len(frames))
    seen, used_frames, held_frames, skipped = _split_frames(frames, poses, holdout)
    Rf, tf = _frame_poses(used_frames, seen, poses, Rs, ts)
    obs, ids = _rig_observations(used_frames, seen, view_of)
    K0 = np.stack([r.params for r in mono])
    priors = tuple((names.index(a), names.index(b), float(d), float(s))
                   for a, b, d, s in baseline_priors)
    held = True if fix_intrinsics is True else tuple(fix)
    n_common = sum(1 for f in used_frames if len(seen[f]) >= 2)
    log(f"joint adjustment: {len(names)} cameras, {len(used_frames)} frames ({n_common} seen by "
        f">= 2 cameras), {len(obs)} corners" + (", intrinsics held" if held is True else "")
        + (f"; frames {', '.join(str(f) for f in held_frames)} held out for validation" if held_frames else ""))
    sol, result = adjust_rig(m.name, K0, (Rs, ts), (Rf, tf), obs, fix_intrinsics=held,
                             baseline_priors=priors)
    if not sol.summary.success:
        raise ValueError(f"the joint rig adjustment did not converge: {sol.summary.brief()}")
    rms_c = []
    for c in range(len(names)):
        r = sol.residuals[obs.camera == c]
        rms_c.append(float(np.sqrt(np.sum(r * r) / max(len(r), 1))))
    rc = RigCalibration(names, m.name, size_of, sol, mono, frames,
                        [f for f in used_frames if len(seen[f]) >= 2], skipped, obs,
                        ids, board, fix_intrinsics, rms_c, {}, {})
    for c in range(1, len(names)):
        d = epipolar_distances(rc, 0, c)
        if d.size:
            rc.epipolar[c] = d
    rc.ranging = ranging_check(rc, 0, 1) if 1 in rc.epipolar else {}
    if held_frames:
        h_obs, h_ids = _rig_observations(held_frames, seen, view_of)
        rc.holdout = holdout_check(rc, h_obs, h_ids, held_frames)
    return rc


def _mono_calibrations(names, dets: dict, board, model: str, fix, sizes: dict | None, engine: str,
                       log):
    """Each camera's own calibration from its detections: (results in `names` order, image
    sizes [(width, height)] px)."""
    from ..calib.calibrate import calibrate_views

    mono, size_of = [], []
    for n in names:
        found = [d for d in dets[n] if getattr(d, "found", True)]
        if sizes and n in sizes:
            w, h = sizes[n]
        elif found and getattr(found[0], "width", 0):
            w, h = found[0].width, found[0].height
        else:
            raise ValueError(f"camera {n!r}: the board was found in none of its "
                             f"{len(dets[n])} images; check --inner-corners and --pattern.")
        log(f"camera {n}: mono calibration from {len(found)} of {len(dets[n])} images")
        try:
            res = calibrate_views(dets[n], w, h, model=model, fix=fix, engine=engine, board=board,
                                  image_names=[d.image for d in dets[n]])
        except ValueError as e:
            raise ValueError(f"camera {n!r}: {e}") from None
        mono.append(res)
        size_of.append((int(w), int(h)))
    return mono, size_of


def _board_poses(names, mono, frames):
    """cam_from_board (R, t m) and the view of every (camera index, frame index) whose view the
    mono calibration used: ({(c, f): (R, t)}, {(c, f): view})."""
    poses, view_of = {}, {}
    for c, n in enumerate(names):
        by_name = {v.image: v for v in mono[c].views if v.used}
        for f, row in enumerate(frames):
            v = by_name.get(row.get(n))
            if v is not None:
                poses[(c, f)] = (v.rotation, v.translation)
                view_of[(c, f)] = v
    return poses, view_of


def _split_frames(frames, poses: dict, holdout: int):
    """Which frames the joint adjustment uses: ({frame: cameras that see it}, frames adjusted,
    frames held out for validation (`holdout` of those seen by >= 2 cameras, evenly spaced),
    [{frame, images, reason}] of the frames that do not constrain the extrinsics)."""
    seen = {f: sorted(c for (c, ff) in poses if ff == f) for f in range(len(frames))}
    used_frames = [f for f in range(len(frames)) if seen[f]]
    skipped = []
    for f, row in enumerate(frames):
        if len(seen[f]) < 2:
            reason = ("board seen by one camera only: used for its intrinsics, not for the "
                      "extrinsics") if seen[f] else "board not found (or view rejected) in any camera"
            skipped.append({"frame": f, "images": dict(row), "reason": reason})
    common = [f for f in used_frames if len(seen[f]) >= 2]
    held_frames = []
    if holdout:
        if holdout < 0 or len(common) - holdout < 3:
            raise ValueError(f"--holdout {holdout}: {len(common)} frames are seen by >= 2 cameras; "
                             f"at least 3 must stay in the adjustment (use --holdout <= {max(len(common) - 3, 0)}).")
        held_frames = sorted({common[int(round(x))] for x in np.linspace(0, len(common) - 1, holdout + 2)[1:-1]})
        used_frames = [f for f in used_frames if f not in held_frames]
    return seen, used_frames, held_frames, skipped


def _frame_poses(used_frames, seen: dict, poses: dict, Rs, ts):
    """Initial rig_from_board (R (n, 3, 3), t (n, 3) m) of each adjusted frame, from the first
    camera that sees it and its initial sensor_from_rig (Rs, ts)."""
    Rf = np.zeros((len(used_frames), 3, 3))
    tf = np.zeros((len(used_frames), 3))
    for j, f in enumerate(used_frames):
        c0 = seen[f][0]
        Rc, tc = poses[(c0, f)]
        # rig_from_board = inv(sensor_from_rig_c0) @ cam_c0_from_board
        Rf[j] = Rs[c0].T @ Rc
        tf[j] = Rs[c0].T @ (tc - ts[c0])
    return Rf, tf


def _rig_observations(frame_list, seen: dict, view_of: dict):
    """(RigObservations of the corners of `frame_list`, frame k of the list being frame index k,
    their board point ids)."""
    cam, frm, pts, pix, ids = [], [], [], [], []
    for j, f in enumerate(frame_list):
        for c in seen[f]:
            v = view_of[(c, f)]
            cam.append(np.full(len(v.pixels), c))
            frm.append(np.full(len(v.pixels), j))
            pts.append(v.object_points)
            pix.append(v.pixels)
            ids.append(v.point_ids)
    return (RigObservations(np.concatenate(cam), np.concatenate(frm), np.concatenate(pts),
                            np.concatenate(pix)), np.concatenate(ids))


def rig_dict(rc: RigCalibration) -> dict:
    """rig.json (the Contract): cameras, extrinsics with sigmas, rms_px, epipolar_rms_px,
    baseline_m, frames_used; plus correlations of the extrinsics, skipped frames, ranging."""

    from ..geometry import so3_np

    s = rc.solution
    m = get_model(rc.model)
    cams = []
    for c, n in enumerate(rc.names):
        cams.append({"name": n, "model": rc.model, "width": rc.sizes[c][0], "height": rc.sizes[c][1],
                     "params": {p: float(v) for p, v in zip(m.param_names, s.intrinsics[c])},
                     "rms_px": rc.camera_rms_px[c]})
    ext = []
    for c, n in enumerate(rc.names):
        R, t = rc.sensor_from_rig(c)
        q = so3_np.quat_from_matrix(R)
        sw, st = s.extrinsic_sigmas(c)
        ext.append({"camera": n, "sensor_from_rig": {"quat_wxyz": q.tolist(), "translation_m": t.tolist()},
                    "sigma_rotation_deg": float(np.degrees(np.sqrt(np.sum(np.square(sw))))),
                    "sigma_translation_m": float(np.sqrt(np.sum(np.square(st)))),
                    "sigma_rotation_deg_xyz": np.degrees(sw).tolist(),
                    "sigma_translation_m_xyz": st.tolist()})
    corr = None
    if s.covariance is not None:
        sd = np.sqrt(np.clip(np.diag(s.covariance), 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            cm = np.where(np.outer(sd, sd) > 0, s.covariance / np.outer(sd, sd), 0.0)
        keep = [j for j, lab in enumerate(s.labels) if _is_extrinsic(lab, len(rc.names))]
        labels = [_label(s.labels[j], rc.names) for j in keep]
        corr = {"labels": labels, "matrix": cm[np.ix_(keep, keep)].tolist(),
                "note": "rotation labels are left increments omega (rad) about the sensor's axes"}
    return {"cameras": cams, "extrinsics": ext, "rms_px": rc.rms_px,
            "epipolar_rms_px": rc.epipolar_rms_px, "baseline_m": rc.baseline_m,
            "frames_used": len(rc.frames_used), "reference": rc.names[0],
            "convention": "sensor_from_rig: p_sensor = R(quat_wxyz) p_rig + translation_m; the first "
                          "camera is the rig reference (identity); sigma_rotation_deg / sigma_translation_m "
                          "= sqrt(trace) of the rotation (left increment, sensor axes) / translation "
                          "covariance, per axis in the *_xyz lists; pixels in "
                          "OpenCV's convention (top-left pixel centre at 0, 0)",
            "fix_intrinsics": rc.fix_intrinsics is True, "correlation": corr,
            "skipped_frames": rc.skipped_frames, "ranging": rc.ranging, "holdout": rc.holdout or None,
            "sigma0": s.sigma0, "termination": s.summary.termination,
            "iterations": int(s.summary.iterations)}


def _is_extrinsic(label: str, C: int) -> bool:
    """A covariance label of a camera's sensor_from_rig block ("sensor2.wx")."""
    return label.startswith("sensor") and int(label[6:].split(".")[0]) < C


def _label(label: str, names) -> str:
    i, k = label[6:].split(".")
    return f"{names[int(i)]}.{k}"


__all__ = ["RigCalibration", "calibrate_rig", "rig_dict", "pair_frames", "read_pairs",
           "initial_extrinsics", "median_relative_pose", "essential", "fundamental",
           "epipolar_distances", "triangulate_pair", "ranging_check", "holdout_check"]
