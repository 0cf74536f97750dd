"""`calibrate_handeye`: hand-eye calibration as one constrained bundle adjustment.

The BundleProblem's images are the camera views at the stations (C_s = cam_from_board, the
board corners as fixed points: `Refine(points=False)`, datum `Gauge.controlled()`) plus two
pose blocks no corner sees, X and Y (see `closed_form` for their meaning in both set-ups).
`term.HandEyeLoopTerm` ties them together: per station the robot pose the unknowns imply,
against the measured one with its noise (rotation sigma, translation sigma) as 6 weighted
rows. So the cost is

    sum_corners |proj(C_s, board point) - pixel|^2 / sigma_px^2
      + sum_s |log(R_Bs^T R_B^s)|^2 / sigma_rot^2 + |t_B^s - t_Bs|^2 / sigma_t^2,

the reprojection errors with the robot poses as measured data: the same estimate as making
the robot poses unknowns with their noise as priors (B_s^ is eliminated in closed form), with
6 unknowns per station for C_s instead. The start: per-station resection (intrinsics fixed)
for C_s, the best of OpenCV's closed forms (the five of cv2.calibrateHandEye and the two of
cv2.calibrateRobotWorldHandEye; lowest reprojection RMS through the views each predicts) for
X and Y. Covariances are the adjustment's posterior (sigma0^2 (J^T J)^-1,
sigma0 from the redundancy), through `BundleResult.camera_covariance`.

Outliers: a station whose 6 loop rows have a chi-square (in units of the given robot sigma)
beyond the 3-sigma level of 6 degrees of freedom (`chi2.ppf(0.9973, 6)` = 20.1), or whose
corners' chi-square (in units of sigma_px) beyond that of 2 n_corners, is flagged;
`reject_outliers=True` re-solves once with the flagged stations' loop rows at weight 0 (their
views then follow their corners alone and no longer pull X, Y).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..geometry import so3, so3_np
from .closed_form import ClosedForm, best_closed_form, predicted_views, y_from_x
from .inputs import RobotPoses, as_robot_poses, check_rotation_axes, check_units, matrix_to_quat
from .term import HandEyeLoopTerm

MIN_CORNERS = 6
MIN_CORNER_SIGMA_PX = 0.01  # the estimated corner sigma's floor (no detector is better)
CHI2_3SIGMA_P = 0.9973  # two-sided 3 sigma of one normal variable
BLOCK_LABELS = ("X.wx", "X.wy", "X.wz", "X.tx", "X.ty", "X.tz",
                "Y.wx", "Y.wy", "Y.wz", "Y.tx", "Y.ty", "Y.tz")


class HandEyeError(RuntimeError):
    """The adjustment did not converge (raised with throw=True)."""


@dataclasses.dataclass
class Station:
    """Per station: name, reprojection RMS (px) and number of corners; the loop residual
    B_s^-1 B^_s as a rotation angle (deg) and a translation (m, base frame, norm); chi-squares
    of its loop rows (robot sigma units) and of its corners (sigma_px units); flagged; used
    (its loop rows in the final solve)."""

    name: str
    rms_px: float
    num_corners: int
    rotation_residual_deg: float
    translation_residual_m: float
    loop_chi2: float
    corner_chi2: float
    flagged: bool
    used: bool
    reason: str = ""


@dataclasses.dataclass
class HandEyeResult:
    """X, Y as rotation (3, 3) / quat_wxyz / translation (m); their posterior covariance over
    BLOCK_LABELS (rotation: left increments omega in rad, X about the axes of X's target frame
    (gripper, or base for eye to hand), Y likewise; translation m), sigmas and correlation;
    per-station residuals; rms_px over every corner; the start (closed forms with their RMS);
    the adjusted intrinsics; the ba Summary."""

    eye_to_hand: bool
    x_rotation: np.ndarray
    x_translation: np.ndarray
    y_rotation: np.ndarray
    y_translation: np.ndarray
    covariance: np.ndarray | None
    stations: list[Station]
    unused: dict
    rms_px: float
    sigma0: float | None
    closed_forms: list[ClosedForm]
    start: str
    model: str
    params: np.ndarray
    intrinsics_sigma: np.ndarray | None
    robot_sigma: tuple[float, float]
    corner_sigma_px: float
    summary: object
    view_rotation: np.ndarray  # (n_used, 3, 3) adjusted cam_from_board of stations_used
    view_translation: np.ndarray
    labels: tuple[str, ...] = BLOCK_LABELS

    @property
    def converged(self) -> bool:
        return bool(self.summary.success)

    @property
    def x_quat_wxyz(self) -> np.ndarray:
        return matrix_to_quat(self.x_rotation[None])[0]

    @property
    def y_quat_wxyz(self) -> np.ndarray:
        return matrix_to_quat(self.y_rotation[None])[0]

    @property
    def sigma(self) -> np.ndarray:
        """(12,) posterior sigmas over BLOCK_LABELS (rad, m); nan without covariance."""
        if self.covariance is None:
            return np.full(12, np.nan)
        return np.sqrt(np.clip(np.diag(self.covariance), 0, None))

    @property
    def correlation(self) -> np.ndarray:
        s = self.sigma
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.covariance / np.outer(s, s) if self.covariance is not None else np.full((12, 12), np.nan)
        return c

    @property
    def stations_used(self) -> list[str]:
        return [s.name for s in self.stations if s.used]

    @property
    def frame_names(self) -> tuple[str, str]:
        """The keys X and Y go by: (gripper_from_camera, base_from_board) eye in hand,
        (base_from_camera, gripper_from_board) eye to hand."""
        return (("base_from_camera", "gripper_from_board") if self.eye_to_hand
                else ("gripper_from_camera", "base_from_board"))

    def to_dict(self) -> dict:
        """handeye.json: its documented keys (for eye to hand, X and Y under their own
        names, see `frame_names`) plus sigmas per block, correlation, stations, start."""
        from .._json import to_json

        s = self.sigma
        xn, yn = self.frame_names
        d = {
            "mode": "eye_to_hand" if self.eye_to_hand else "eye_in_hand",
            xn: {"quat_wxyz": self.x_quat_wxyz, "translation_m": self.x_translation,
                 "sigma_rotation_deg": np.degrees(s[0:3]), "sigma_translation_m": s[3:6]},
            yn: {"quat_wxyz": self.y_quat_wxyz, "translation_m": self.y_translation,
                 "sigma_rotation_deg": np.degrees(s[6:9]), "sigma_translation_m": s[9:12]},
            "sigma_rotation_deg": float(np.degrees(np.sqrt(np.sum(np.square(s[0:3]))))),
            "sigma_translation_m": float(np.sqrt(np.sum(np.square(s[3:6])))),
            "sigma_note": (f"posterior sigmas of {xn}: the top-level sigma_rotation_deg / "
                           "sigma_translation_m are sqrt(trace) of its rotation / translation "
                           f"covariance; per axis under {xn} and {yn} (rotation about the axes of "
                           "the frame each maps into: left increments); scaled by sigma0^2"),
            "rms_px": self.rms_px,
            "stations_used": self.stations_used,
            "converged": self.converged,
            "termination": f"{self.summary.termination} ({self.summary.termination_message})",
            "sigma0": self.sigma0,
            "correlation": {"labels": list(self.labels), "matrix": self.correlation},
            "stations": [dataclasses.asdict(st) for st in self.stations],
            "stations_flagged": [st.name for st in self.stations if st.flagged],
            "unused": self.unused,
            "robot_sigma": {"rotation_deg": self.robot_sigma[0], "translation_m": self.robot_sigma[1]},
            "corner_sigma_px": self.corner_sigma_px,
            "start": self.start,
            "closed_forms": [{"method": f.method, "rms_px": f.rms_px,
                              xn: {"quat_wxyz": matrix_to_quat(f.x_rotation[None])[0],
                                   "translation_m": f.x_translation}} for f in self.closed_forms],
            "camera": {"model": self.model, "params": self.params,
                       "sigma": self.intrinsics_sigma, "pixel_origin": "opencv"},
        }
        return to_json(d)


# ----------------------------------------------------------------------------- inputs


def _calibration(calibration):
    """(model name, params (p,) OpenCV pixel origin, width, height, held names)."""
    from ..camera import get_model, shift_pixel_origin
    from ..io.calibration import calibration_arrays, load_calibration

    if isinstance(calibration, (str, os.PathLike)):
        calibration = load_calibration(calibration)
    if isinstance(calibration, tuple):
        model, params = calibration[0], np.asarray(calibration[1], np.float64)
        return get_model(model).name, params, None, None, ()
    calib = dict(calibration)
    calib.setdefault("_path", "calibration")
    model = get_model(calib["model"])
    mean, _, sigma = calibration_arrays(calib)
    if calib.get("pixel_origin", "opencv") == "colmap":
        mean = np.asarray(shift_pixel_origin(model.name, mean, -0.5))
    has_sigma = bool(calib.get("sigma"))
    held = tuple(n for n, s in zip(model.param_names, sigma) if has_sigma and not s > 0)
    return model.name, mean, calib.get("width"), calib.get("height"), held


def _corner_set(corners):
    from ..calib.corners_io import CornerSet, read_corners

    return corners if isinstance(corners, CornerSet) else read_corners(corners)


def _match(poses: RobotPoses, cs, unused: dict):
    """Stations: (pose index, view) pairs matched by image name (by order when the corners
    file has no image_names and the counts agree)."""
    views = cs.views
    named = not all(v.image == f"view{i:03d}" for i, v in enumerate(views))
    if not named:
        if len(views) != len(poses.names):
            raise ValueError(f"{cs.path}: holds no image_names, and its {len(views)} views cannot be "
                             f"matched by order to {len(poses.names)} robot poses; add image_names "
                             f"(the poses' image column) to the corners file.")
        return list(enumerate(views))
    index = {n: i for i, n in enumerate(poses.names)}
    pairs = []
    for v in views:
        if v.image in index:
            pairs.append((index[v.image], v))
        else:
            unused[v.image] = "no robot pose for this image"
    have = {v.image for v in views}
    for n in poses.names:
        if n not in have:
            unused[n] = "no corners for this image"
    if not pairs:
        raise ValueError(f"{cs.path}: none of its image_names matches an image of the robot poses "
                         f"(e.g. {views[0].image!r} vs {poses.names[0]!r}); name the images alike.")
    return pairs


# ----------------------------------------------------------------------------- the solve


def calibrate_handeye(robot_poses, corners, calibration, *, eye_to_hand: bool = False,
                      refine_intrinsics: bool = False, robot_sigma=(0.01, 1e-4),
                      corner_sigma_px: float | None = None, reject_outliers: bool = False,
                      start=None, max_steps: int = 100, throw: bool = True,
                      log=None) -> HandEyeResult:
    """Hand-eye calibration (see module docstring).

    Args:
        robot_poses: base_from_gripper per station: a poses.csv path, a `RobotPoses`, (n, 4, 4)
            matrices or a (rotation, translation) pair (metres).
        corners: corners file path (as `calibrate --corners`, with image_names matching the
            poses' image column) or a `CornerSet`.
        calibration: calibration.json path or dict (jaxcal.io.calibration), or (model, params)
            in OpenCV's pixel convention.
        eye_to_hand: camera fixed in the base, board on the gripper.
        refine_intrinsics: adjust the intrinsics with the rest (those with sigma > 0 in the
            calibration, every one when it has no sigmas); otherwise held.
        robot_sigma: (rotation deg, translation m) standard deviation of the robot poses.
        corner_sigma_px: corner standard deviation; None: the per-view resection's sigma0
            (at least MIN_CORNER_SIGMA_PX).
        reject_outliers: re-solve once without the flagged stations' loop rows.
        start: None (best closed form) or a ClosedForm (e.g. to test convergence).
        max_steps: LM steps. throw: raise HandEyeError unless converged.
    Returns:
        HandEyeResult.
    Raises:
        ValueError: degenerate stations, millimetres, non-orthonormal rotations, too few
            corners, mismatched names or image size. HandEyeError: no convergence (throw).
    """
    from .. import ba
    from ..runtime.x64 import require_x64
    from ..calib.calibrate import GAUGE
    from ..camera import get_model

    require_x64()
    log = log or (lambda *_: None)
    cs = _corner_set(corners)
    model, params, cw, ch, held = _calibration(calibration)
    m = get_model(model)
    if cw and ch and (int(cw), int(ch)) != (cs.width, cs.height):
        raise ValueError(f"{cs.path}: images are {cs.width}x{cs.height} px but the calibration is for "
                         f"{int(cw)}x{int(ch)} px; use the calibration of this camera and resolution.")
    names = None if not isinstance(robot_poses, np.ndarray) and not isinstance(robot_poses, tuple) \
        else cs.image_names
    poses = as_robot_poses(robot_poses, names=names)
    check_units(poses)
    unused: dict = {}
    idx, views = _usable_stations(poses, cs, unused)
    names = [v.image for v in views]
    rR, rt = poses.rotation[idx], poses.translation[idx]
    check_rotation_axes(rR, names, where=f"robot poses ({len(names)} stations with corners)")
    cR, ct, sigma0 = _resect_views(m, params, views)
    if corner_sigma_px is None:
        # floored at MIN_CORNER_SIGMA_PX: noise-free (simulated) corners must not weigh 1e12
        corner_sigma_px = max(float(sigma0), MIN_CORNER_SIGMA_PX) if np.isfinite(sigma0) else 1.0
    # units against the views: camera centres in the board frame (eye in hand) or board origins
    # in the camera frame (eye to hand) move like the gripper
    cam_motion = ct if eye_to_hand else -np.einsum("nji,nj->ni", cR, ct)
    check_units(RobotPoses(names, rR, rt, [poses.where[i] for i in idx]), cam_motion, eye_to_hand)
    obj = np.concatenate([v.object_points for v in views])
    pix = np.concatenate([v.pixels for v in views])
    obs_st = np.concatenate([np.full(len(v.pixels), k) for k, v in enumerate(views)])
    best, forms = best_closed_form(rR, rt, cR, ct, model, params, obj, obs_st, pix, eye_to_hand)
    log("closed forms (reprojection RMS px): "
        + ", ".join(f"{f.method} {f.rms_px:.3f}" for f in forms) + f"; start: {best.method}")
    if start is not None:
        best = start
    if not np.isfinite(best.rms_px) and start is None:
        raise ValueError("robot poses and board views disagree: no closed form predicts views with "
                         "the board in front of the camera; check the pose convention "
                         "(base_from_gripper) and --eye-to-hand.")
    n = len(views)
    sig_rot, sig_t = float(np.radians(robot_sigma[0])), float(robot_sigma[1])
    if not (sig_rot > 0 and sig_t > 0):
        raise ValueError(f"robot_sigma must be positive (rotation deg, translation m), got {robot_sigma}.")
    problem = _handeye_problem(model, params, cR, ct, best, obj, pix, obs_st, corner_sigma_px, names,
                               (cs.width, cs.height))
    free = ()
    if refine_intrinsics:
        gauge_held = (GAUGE[m.name][1],) if m.name in GAUGE else ()
        free = tuple(p for p in m.param_names if p not in held and p not in gauge_held)
        if not free:
            raise ValueError(f"refine_intrinsics: the calibration holds every {m.name} parameter (sigma 0); "
                             f"give sigmas > 0 for those to refine, or leave the intrinsics fixed.")
    refine = ba.Refine(intrinsics=free, points=False)
    opts = ba.SolveOptions(max_steps=max_steps, ftol=1e-12, xtol=1e-12, gtol=1e-14, covariance=True)
    result, stations = _solve_with_loop(problem, refine, opts, views, names, rR, rt, sig_rot, sig_t,
                                        corner_sigma_px, eye_to_hand, reject_outliers, log)
    out = result.problem
    Rall = so3_np.matrix_from_quat(np.asarray(out.quat_wxyz, np.float64))
    tall = np.asarray(out.translation, np.float64)
    cov, intr_sigma = _result_sigmas(result, m, n)
    hr = HandEyeResult(
        eye_to_hand=eye_to_hand, x_rotation=Rall[n], x_translation=tall[n], y_rotation=Rall[n + 1],
        y_translation=tall[n + 1], covariance=cov, stations=stations, unused=unused,
        rms_px=float(result.summary.rms_px), sigma0=result.summary.sigma0, closed_forms=forms,
        start=best.method, model=model, params=np.asarray(out.intrinsics[0], np.float64),
        intrinsics_sigma=intr_sigma, robot_sigma=(float(robot_sigma[0]), sig_t),
        corner_sigma_px=float(corner_sigma_px), summary=result.summary,
        view_rotation=Rall[:n], view_translation=tall[:n])
    if throw and not hr.converged:
        raise HandEyeError(f"hand-eye adjustment did not converge: {result.summary.brief()}")
    return hr


def _usable_stations(poses: RobotPoses, cs, unused: dict):
    """(pose index (n,), views) of the stations with a robot pose and >= MIN_CORNERS corners;
    the others are recorded in `unused` {image: reason}."""
    pairs = _match(poses, cs, unused)
    kept = []
    for i, v in pairs:
        if len(v.pixels) < MIN_CORNERS:
            unused[v.image] = f"{len(v.pixels)} corners (fewer than {MIN_CORNERS})"
        else:
            kept.append((i, v))
    if not kept:
        raise ValueError(f"{cs.path}: no view with {MIN_CORNERS} or more corners matches a robot pose.")
    return np.array([i for i, _ in kept]), [v for _, v in kept]


def _resect_views(m, params, views):
    """The start: per-view resection (PnP on normalised rays, then pixel LM with intrinsics
    fixed). Returns cam_from_board rotations (n, 3, 3), translations (n, 3) m and the
    resection's sigma0 (px)."""
    from ..calib.calibrate import _normalized, _solve_pnp, resect

    R0, t0 = [], []
    for v in views:
        xy, ok = _normalized(m, params, v.pixels)
        if ok.sum() < MIN_CORNERS:
            xy, ok = _normalized(m, params, v.pixels, min_z=0.05)
        R, t = _solve_pnp(v.object_points[ok], xy[ok], np.eye(3))
        R0.append(R)
        t0.append(t)
    res = resect(m, params, views, np.array(R0), np.array(t0))
    return res.rotation, res.translation, res.sigma0


def _handeye_problem(model: str, params, cR, ct, best, obj, pix, obs_st, corner_sigma_px: float,
                     names, size):
    """The BundleProblem of the adjustment: parameter blocks "station" (pose rows 0..n-1,
    the stations' cam_from_board (cR, ct)), "X" (row n) and "Y" (row n + 1) (started from the closed form `best`); the
    board corners `obj` are its points, `pix` (px) its observations of station `obs_st`."""
    from .. import ba

    n = len(cR)
    xR, xt, yR, yt = best.x_rotation, best.x_translation, best.y_rotation, best.y_translation
    uniq, inverse = np.unique(np.round(obj, 12), axis=0, return_inverse=True)
    quat = matrix_to_quat(np.concatenate([cR, xR[None], yR[None]]))
    return ba.BundleProblem(
        model=model, intrinsics=params[None].copy(), image_camera=np.zeros(n + 2, np.int64),
        quat_wxyz=quat, translation=np.concatenate([ct, xt[None], yt[None]]),
        points=uniq.astype(np.float64), obs_pixels=pix, obs_image=obs_st.astype(np.int64),
        obs_point=np.asarray(inverse, np.int64).ravel(),
        obs_sigma_px=np.full(len(pix), corner_sigma_px),
        image_names=tuple(names) + ("X", "Y"), pose_blocks=(("station", n), ("X", 1), ("Y", 1)),
        camera_sizes=np.array([[size[0], size[1]]], np.int64))


def _solve_with_loop(problem, refine, opts, views, names, rR, rt, sig_rot: float, sig_t: float,
                     corner_sigma_px: float, eye_to_hand: bool, reject_outliers: bool, log):
    """Solve with the hand-eye loop term (robot sigmas `sig_rot` rad, `sig_t` m); with
    `reject_outliers`, once more without the loop rows of the flagged stations (while >= 3
    remain). Returns (BundleResult, stations, those left out marked flagged)."""
    import jax.numpy as jnp

    from .. import ba

    n = len(views)
    weights = np.ones(n)
    flagged = np.zeros(n, bool)
    rounds = 2 if reject_outliers else 1
    for rnd in range(rounds):
        term = HandEyeLoopTerm(station_img=jnp.arange(n, dtype=jnp.int32),
                               robot_R=jnp.asarray(rR, jnp.float64), robot_t=jnp.asarray(rt, jnp.float64),
                               rot_weight=jnp.asarray(weights / sig_rot),
                               trans_weight=jnp.asarray(weights / sig_t),
                               eye_to_hand=jnp.asarray(1.0 if eye_to_hand else 0.0),
                               x_img=problem.pose_index("X"), y_img=problem.pose_index("Y"))
        result = ba.solve(problem, refine=refine, gauge=ba.Gauge.controlled(), options=opts,
                          throw=False, terms=(term,))
        stations, flagged_now = _stations(result, views, names, rR, rt, sig_rot, sig_t,
                                          corner_sigma_px, eye_to_hand, weights > 0)
        if rnd + 1 < rounds and flagged_now.any() and (weights > 0).sum() - flagged_now.sum() >= 3:
            log(f"re-solving without the loop rows of {', '.join(np.array(names)[flagged_now])}")
            weights = np.where(flagged_now, 0.0, weights)
            flagged = flagged | flagged_now
            continue
        break
    for s, f in zip(stations, flagged):
        if f:
            s.flagged = True
            s.reason = "loop rows left out (outlier)"
    return result, stations


def _result_sigmas(result, m, n: int):
    """(covariance (12, 12) of X then Y, each (wx, wy, wz rad, tx, ty, tz m), or None; intrinsic
    sigmas (num_params,) in the model's order, 0 for held ones, or None when not refined)."""
    cov = intr_sigma = None
    try:
        cc = result.camera_covariance()
    except ValueError:
        cc = None
    if cc is not None:
        pos = {lab: k for k, lab in enumerate(cc["labels"])}
        sel = [pos[f"{b}.{c}"] for b in ("X", "Y") for c in ("wx", "wy", "wz", "tx", "ty", "tz")]
        cov = np.asarray(cc["cov"])[np.ix_(sel, sel)]
    if result.intrinsics_report:
        rep = result.intrinsics_report[0]
        intr_sigma = np.zeros(m.num_params)
        for nm, sg in zip(rep["names"], rep["sigma"]):
            intr_sigma[m.index(nm)] = sg
    return cov, intr_sigma


def _stations(result, views, names, rR, rt, sig_rot, sig_t, sigma_px, eye_to_hand, used):
    """Per-station residuals (Station list) and the flags (see module docstring)."""
    from scipy.stats import chi2

    from .closed_form import _compose, _inv

    out = result.problem
    n = len(views)
    R = so3_np.matrix_from_quat(np.asarray(out.quat_wxyz, np.float64))
    t = np.asarray(out.translation, np.float64)
    c, x, y = (R[:n], t[:n]), (R[n], t[n]), (R[n + 1], t[n + 1])
    if eye_to_hand:
        bR, bt = _compose(*_compose(*x, *c), *_inv(*y))
    else:
        bR, bt = _compose(*_compose(*y, *_inv(*c)), *_inv(*x))
    dR = np.einsum("nji,njk->nik", rR, bR)
    w = np.asarray(so3.log(dR))
    dt = bt - rt
    loop_chi2 = np.sum(w * w, 1) / sig_rot**2 + np.sum(dt * dt, 1) / sig_t**2
    rms = np.asarray(result.per_image["rms_px"])[:n]
    cnt = np.asarray(result.per_image["num_obs"])[:n]
    corner_chi2 = rms**2 * cnt / sigma_px**2
    lim_loop = chi2.ppf(CHI2_3SIGMA_P, 6)
    flags = (loop_chi2 > lim_loop) | (corner_chi2 > chi2.ppf(CHI2_3SIGMA_P, 2 * np.maximum(cnt, 1)))
    st = [Station(names[k], float(rms[k]), int(cnt[k]), float(np.degrees(np.linalg.norm(w[k]))),
                  float(np.linalg.norm(dt[k])), float(loop_chi2[k]), float(corner_chi2[k]),
                  bool(flags[k]), bool(used[k])) for k in range(n)]
    return st, flags


def views_from_xy(result: HandEyeResult, robot_R, robot_t):
    """cam_from_board (R, t) that X, Y of `result` predict for robot poses (e.g. held-out
    stations)."""
    return predicted_views(result.x_rotation, result.x_translation, result.y_rotation,
                           result.y_translation, robot_R, robot_t, result.eye_to_hand)


__all__ = ["calibrate_handeye", "HandEyeResult", "Station", "HandEyeError", "views_from_xy",
           "y_from_x"]
