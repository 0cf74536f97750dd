"""`calibrate_axis`: the rotation axis of a turntable (rotary stage) relative to a camera, as
one constrained bundle adjustment of every corner at every position (`jaxcal.ba.solve` with
the terms of `term.py`), started from Niu et al.'s circle-fit + PCA baseline (`baseline.py`).

Model: the board pose at position k is cam_from_board_k = inv(A) Rz(theta_k) A cam_from_board_0,
A = axis_from_camera (its z axis the rotation axis direction, its origin a point on the axis;
4 DOF once its roll about z and its slide along z, the two gauge freedoms, are held). The
angles theta_k (position 0 at 0) are unknowns; with encoder angles each has a prior
N(enc_k - enc_0, angle_sigma_deg^2). Board corners are fixed points (the datum); the camera's
intrinsics are held at the calibration unless `refine_intrinsics`.

Reported in the camera frame (x right, y down, z along the optical axis, m):
* direction: unit; the axis about which the stage turns right-handedly from one position to the
  next in file order, or, with encoder angles, about which those angles increase;
* point_m: the point of the axis closest to the camera centre;
* sigma_direction_deg: sqrt(trace Cov(direction)) in degrees (the RMS angle between the true
  and the adjusted axis to first order; Cov has rank 2, normal to the direction);
  sigma_point_m: per camera axis (Cov(point_m) has rank 2, normal to the direction). The
  covariance is the adjustment's posterior, scaled by sigma0^2 (a posteriori);
* rms_px: reprojection RMS over every corner of every position, sqrt(sum |r|^2 / n_corners).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..geometry import so3, so3_np
from .baseline import BaselineResult, board_poses, circle_pca_axis
from .simulate import frame_from_axis, rot_z
from .term import AXIS, BOARD0, AxisReprojectionTerm, EncoderPrior, MountedReprojectionTerm, board_from_blocks

DEFAULT_SIGMA_PX = 0.2
DEFAULT_ANGLE_SIGMA_DEG = 0.01


@dataclasses.dataclass
class AxisResult:
    """The adjusted axis (camera frame, see module docstring) and its diagnostics."""

    direction: np.ndarray  # (3,)
    point_m: np.ndarray  # (3,)
    sigma_direction_deg: float
    sigma_point_m: np.ndarray  # (3,)
    cov_direction: np.ndarray  # (3, 3), rad^2
    cov_point: np.ndarray  # (3, 3), m^2
    rms_px: float
    rms_px_per_position: np.ndarray  # (K,)
    angle_deg: np.ndarray  # (K,) adjusted stage angle of each position (position 0: 0)
    sigma_angle_deg: np.ndarray  # (K,) (position 0: 0, by definition)
    encoder_deg: np.ndarray | None  # (K,) enc_k - enc_0
    board0_R: np.ndarray  # (3, 3) cam_from_board at position 0
    board0_t: np.ndarray  # (3,)
    baseline: BaselineResult
    names: list[str]
    summary: object  # jaxcal.ba.Summary
    sigma0: float
    warnings: list[str]
    intrinsics: dict  # name -> value (OpenCV pixel origin): the calibration's, or refined
    intrinsics_sigma: dict  # name -> posterior sigma of the refined ones ({} when held)
    mounted: dict | None = None  # the axis in a mounted camera's frame (`bridge`), see _mounted_axis

    @property
    def angle_to_optical_axis_deg(self) -> float:
        """Angle between the axis and the camera's optical axis (z), as lines (0-90 deg)."""
        return line_angle_deg(self.direction, [0.0, 0.0, 1.0])

    @property
    def baseline_angle_to_adjusted_deg(self) -> float:
        return line_angle_deg(self.direction, self.baseline.direction)

    @property
    def encoder_residual_deg(self) -> np.ndarray | None:
        if self.encoder_deg is None:
            return None
        return (self.angle_deg - self.encoder_deg + 180.0) % 360.0 - 180.0

    def to_json(self) -> dict:
        """axis.json content (the contract's keys first)."""
        b = self.baseline
        enc = self.encoder_residual_deg
        return {
            "direction": self.direction.tolist(),
            "point_m": self.point_m.tolist(),
            "sigma_direction_deg": self.sigma_direction_deg,
            "sigma_point_m": self.sigma_point_m.tolist(),
            "rms_px": self.rms_px,
            "baseline_circle_pca": {
                "direction": b.direction.tolist(), "point_m": b.point_m.tolist(),
                "angle_to_adjusted_deg": self.baseline_angle_to_adjusted_deg,
                "angle_to_optical_axis_deg": line_angle_deg(b.direction, [0.0, 0.0, 1.0]),
                "direction_source": b.direction_source, "span_deg": b.span_deg,
                "circle_rms_m": float(np.sqrt(np.mean(b.circle_rms_m**2))),
            },
            "frame": "camera (x right, y down, z along the optical axis), m",
            "sign_convention": ("direction: the stage turns right-handedly about it from one "
                                "position to the next (file order), or as the encoder angles "
                                "increase; point_m: the axis point closest to the camera centre"),
            "sigma_convention": ("posterior, scaled by sigma0^2; sigma_direction_deg = "
                                 "sqrt(trace Cov(direction)); sigma_point_m per camera axis"),
            "angle_to_optical_axis_deg": self.angle_to_optical_axis_deg,
            "sigma0": self.sigma0,
            "cov_direction_rad2": self.cov_direction.tolist(),
            "cov_point_m2": self.cov_point.tolist(),
            "positions": [
                {"image": n, "angle_deg": float(a), "sigma_angle_deg": float(s),
                 "encoder_deg": None if self.encoder_deg is None else float(self.encoder_deg[k]),
                 "encoder_residual_deg": None if enc is None else float(enc[k]),
                 "rms_px": float(r)}
                for k, (n, a, s, r) in enumerate(zip(self.names, self.angle_deg,
                                                     self.sigma_angle_deg, self.rms_px_per_position))],
            "intrinsics": self.intrinsics,
            "intrinsics_sigma": self.intrinsics_sigma,
            "solver": {"iterations": self.summary.iterations,
                       "termination": self.summary.termination,
                       "initial_cost": self.summary.initial_cost,
                       "final_cost": self.summary.final_cost},
            "warnings": list(self.warnings),
            "mounted_camera": self.mounted,
        }


def line_angle_deg(a, b) -> float:
    """Angle between two lines with directions a, b (deg, 0-90)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    c = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    s = np.linalg.norm(np.cross(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arctan2(s, c)))


def axis_frame(direction, point_m):
    return frame_from_axis(direction, point_m)


def predict_board_poses(direction, point_m, board0_R, board0_t, angle_deg):
    """cam_from_board (R (n, 3, 3), t (n, 3)) at stage angles `angle_deg` (relative to
    position 0) from an axis (camera frame) and the board pose at position 0."""
    Ra, ta = axis_frame(direction, point_m)
    Rs, ts = [], []
    for a in np.radians(np.atleast_1d(np.asarray(angle_deg, np.float64))):
        R, t = board_from_blocks(board0_R, board0_t, Ra, ta, rot_z(a))
        Rs.append(np.asarray(R))
        ts.append(np.asarray(t))
    return np.asarray(Rs), np.asarray(ts)


def _calibration(calibration):
    """(model, params in OpenCV's pixel origin, width, height) of a calibration.json dict."""
    from ..camera import get_model, shift_pixel_origin
    from ..io.calibration import calibration_arrays

    model = get_model(calibration["model"]).name
    mean, _, _ = calibration_arrays(calibration)
    if calibration.get("pixel_origin", "opencv") == "colmap":
        mean = np.asarray(shift_pixel_origin(model, mean, -0.5))
    return model, np.asarray(mean, np.float64), calibration.get("width"), calibration.get("height")


def _pixels_per_position(model, params, R, t, views):
    from ..camera import img_from_cam

    out = []
    for Rk, tk, v in zip(R, t, views):
        uv, _ = img_from_cam(model, params, np.asarray(v.object_points) @ Rk.T + tk)
        out.append(np.asarray(uv) - np.asarray(v.pixels))
    return out


def calibrate_axis(views, calibration: dict, angle_deg=None, *,
                   angle_sigma_deg: float = DEFAULT_ANGLE_SIGMA_DEG,
                   sigma_px: float = DEFAULT_SIGMA_PX, refine_intrinsics: bool = False,
                   min_span_deg: float = 30.0, image_size=None, names=None,
                   max_steps: int = 100, bridge=None) -> AxisResult:
    """The rotation axis relative to the camera by one constrained bundle adjustment.

    Args:
        views: K >= 3 corner views of the board on the stage, one per position
            (`jaxcal.calib.corners_io.CornerView`: pixels (n, 2) OpenCV origin, object_points
            (n, 3) board frame m, point_ids (n,)); position 0 is the first.
        calibration: the camera's calibration.json content (`jaxcal.io.calibration.
            load_calibration`), held fixed unless `refine_intrinsics`.
        angle_deg: optional (K,) encoder angles (deg); priors N(enc_k - enc_0,
            angle_sigma_deg^2) on the stage angles. Without them the angles are unknowns.
        sigma_px: a-priori corner standard deviation (px).
        refine_intrinsics: also adjust the intrinsics with a sigma > 0 in the calibration
            (every parameter when it has no sigmas).
        min_span_deg: refuse positions spanning less of the circle (ValueError).
        image_size: (w, h) of the corners, checked against the calibration's.
        names: position names (default view.image).
        bridge: Niu et al.'s set-up, the axis relative to a second camera that turns with the
            stage: (watcher_large, mounted_large, mounted_calibration): the corners of one
            large static board seen at position 0 by this (watching) camera (a `CornerView`),
            the mounted camera's view of it at position 0 (a `CornerView`) or its views at
            several positions (a list, each named as its position, position 0 included), and
            the mounted camera's calibration.json content (same model, held like this
            camera's). The adjustment then also holds L = watcher_from_large and T =
            mounted_from_watcher (`MountedReprojectionTerm`: mounted_k_from_large = T inv(A)
            Rz(theta_k)^T A L), and the result's `mounted` gives the axis in the mounted
            camera's frame with the joint covariance.
    Returns:
        AxisResult.
    Raises:
        ValueError: bad input (too few positions, too small a span, size or count mismatch).
        jaxcal.ba.SolveError: the adjustment did not converge.
    """
    from .. import ba
    from ..runtime.x64 import require_x64
    from ..camera import get_model

    require_x64()
    model, params, cw, ch = _calibration(calibration)
    where = calibration.get("_path", "calibration")
    if image_size is not None and cw and ch and (int(cw), int(ch)) != tuple(int(x) for x in image_size):
        raise ValueError(f"--calibration {where}: calibrated for {cw}x{ch} px but the corners are "
                         f"{image_size[0]}x{image_size[1]} px; rescale the calibration first.")
    K = len(views)
    names = [v.image for v in views] if names is None else list(names)
    enc = _encoder_angles(angle_deg, angle_sigma_deg, K)
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be positive, got {sigma_px}.")
    base = circle_pca_axis(model, params, views, angle_deg, min_span_deg=min_span_deg)
    Ra0, ta0 = axis_frame(base.direction, base.point_m)
    theta0 = np.radians(enc if enc is not None else base.angle_deg)
    uniq, pt_of = _board_points(views)
    Rblocks = [base.rotation[0], Ra0] + [rot_z(a) for a in theta0[1:]]
    tblocks = [base.translation[0], ta0] + [np.zeros(3)] * (K - 1)
    intrinsics = params[None]
    image_camera = np.zeros(K + 1, np.int64)
    points = uniq
    obs_px = np.asarray(views[0].pixels, np.float64)
    obs_img = np.zeros(len(views[0].pixels), np.int64)
    obs_pt = pt_of[0].astype(np.int64)
    extra_terms = []
    if bridge is not None:
        (R_lt, t_lt, intrinsics, image_camera, points, obs_px, obs_img, obs_pt,
         mounted_term) = _bridge_blocks(bridge, model, params, names, K, sigma_px, image_camera,
                                        points, obs_px, obs_img, obs_pt)
        Rblocks += R_lt
        tblocks += t_lt
        extra_terms.append(mounted_term)
    quat = so3_np.quat_from_matrix(Rblocks)
    problem = ba.BundleProblem(
        model=model, intrinsics=intrinsics, image_camera=image_camera,
        quat_wxyz=quat, translation=np.asarray(tblocks, np.float64), points=points,
        obs_pixels=obs_px, obs_image=obs_img, obs_point=obs_pt,
        obs_sigma_px=np.full(len(obs_px), float(sigma_px)),
        pose_blocks=_pose_blocks(K, bridge is not None))
    terms = [*_axis_terms(views, pt_of, sigma_px, enc, angle_sigma_deg), *extra_terms]
    held = [(AXIS, 2), (AXIS, 5)] + [(1 + k, d) for k in range(1, K) for d in (0, 1, 3, 4, 5)]
    intr = _refined_intrinsics(calibration, model) if refine_intrinsics else ()
    result = ba.solve(problem, refine=ba.Refine(intrinsics=intr, points=False,
                                                fixed_pose_dofs=tuple(held)),
                      gauge=ba.Gauge.controlled(),
                      options=ba.SolveOptions(covariance=True, ftol=1e-12, xtol=1e-12,
                                              max_steps=max_steps),
                      terms=tuple(terms), throw=False)
    s = result.summary
    if not s.success:
        raise ba.SolveError(f"turntable adjustment did not converge: {s.brief()}")
    out = result.problem
    Rf = so3_np.matrix_from_quat(np.asarray(out.quat_wxyz, np.float64))
    tf = np.asarray(out.translation, np.float64)
    params_f = np.asarray(out.intrinsics[0], np.float64)
    R0 = so3_np.matrix_from_quat(np.asarray(quat, np.float64))
    dp, cov_d, cov_p, lab, C = _axis_posterior(result, Rf, tf, R0)
    mounted = None
    if bridge is not None:
        mounted = _mounted_axis(result, Rf, tf, R0, K, lab, C)
        # the paper's chain: the circle + PCA axis carried over by the two PnP poses of the large board
        db = R0[K + 2] @ base.direction
        mounted["baseline_circle_pca"] = {
            "direction": db.tolist(), "angle_to_optical_axis_deg": line_angle_deg(db, [0.0, 0.0, 1.0]),
            "angle_to_adjusted_deg": line_angle_deg(db, mounted["direction"])}
    theta, sig_theta = _stage_angles(Rf, theta0, lab, C)
    Rb, tb = predict_board_poses(dp[:3], dp[3:], Rf[BOARD0], tf[BOARD0], np.degrees(theta))
    rms, per = _position_rms(_pixels_per_position(model, params_f, Rb, tb, views))
    pnames = get_model(model).param_names
    isig, warnings = _intrinsics_report(result, base.warnings)
    return AxisResult(direction=dp[:3], point_m=dp[3:],
                      sigma_direction_deg=float(np.degrees(np.sqrt(max(np.trace(cov_d), 0.0)))),
                      sigma_point_m=np.sqrt(np.maximum(np.diag(cov_p), 0.0)), cov_direction=cov_d,
                      cov_point=cov_p, rms_px=rms, rms_px_per_position=per,
                      angle_deg=np.degrees(theta), sigma_angle_deg=np.degrees(sig_theta),
                      encoder_deg=enc, board0_R=Rf[BOARD0], board0_t=tf[BOARD0], baseline=base,
                      names=names, summary=s, sigma0=float(s.sigma0 or np.nan), warnings=warnings,
                      intrinsics={n: float(v) for n, v in zip(pnames, params_f)},
                      intrinsics_sigma=isig, mounted=mounted)


def _refined_intrinsics(calibration: dict, model: str):
    """The intrinsics `refine_intrinsics` adjusts: those with a sigma > 0 in the calibration,
    or "all" when it gives none."""
    from ..camera import get_model

    sig = calibration.get("sigma") or {}
    names_m = get_model(model).param_names
    return tuple(n for n in names_m if float(sig.get(n, 0.0) or 0.0) > 0) or "all"


def _intrinsics_report(result, base_warnings) -> tuple[dict, list]:
    """({intrinsic: posterior sigma} of the refined intrinsics, the warnings: the start's
    `base_warnings` and the intrinsics report's)."""
    warnings = list(base_warnings)
    isig = {}
    for g in result.intrinsics_report or []:
        isig = {n: float(v) for n, v in zip(g["names"], g["sigma"])}
        warnings += [f"intrinsics: {w}" for w in g["warnings"]]
    return isig, warnings


def _board_points(views):
    """The board's distinct corners (n_pt, 3) m, held as the problem's points, and for each
    position the point index of each of its corners."""
    allobj = np.concatenate([np.asarray(v.object_points, np.float64) for v in views])
    uniq, inverse = np.unique(np.round(allobj, 12), axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    sizes = np.cumsum([0] + [len(v.pixels) for v in views])
    return uniq, [inverse[sizes[k]:sizes[k + 1]] for k in range(len(views))]


def _axis_terms(views, pt_of, sigma_px: float, enc, angle_sigma_deg: float):
    """(AxisReprojectionTerm of the corners at positions 1..K-1, EncoderPrior on their stage
    angles)."""
    K = len(views)
    n_obs = sum(len(v.pixels) for v in views[1:])
    term = AxisReprojectionTerm(
        pixels=jnp.asarray(np.concatenate([np.asarray(v.pixels, np.float64) for v in views[1:]])),
        weight=jnp.full(int(n_obs), 1.0 / sigma_px),
        obs_img=jnp.asarray(np.concatenate([np.full(len(views[k].pixels), 1 + k) for k in range(1, K)]),
                            jnp.int32),
        obs_pt=jnp.asarray(np.concatenate(pt_of[1:]), jnp.int32))
    # the encoder term is there without encoder angles too (weight 0: no information), so
    # both share one compiled solve
    prior = EncoderPrior(image=jnp.arange(2, K + 1, dtype=jnp.int32),
                         angle=jnp.asarray(np.radians(enc[1:]) if enc is not None else np.zeros(K - 1)),
                         weight=jnp.full(K - 1, 1.0 / np.radians(angle_sigma_deg) if enc is not None else 0.0))
    return term, prior


def _stage_angles(Rf, theta0, lab: dict, C):
    """Adjusted stage angles (K,) rad, on the start's winding `theta0`, and their sigmas (K,) rad
    from the covariance `C` (labels `lab`); position 0 is 0 by definition."""
    K = len(theta0)
    theta = np.array([0.0] + [float(np.arctan2(Rf[1 + k][1, 0], Rf[1 + k][0, 0])) for k in range(1, K)])
    theta = theta0 + (theta - theta0 + np.pi) % (2 * np.pi) - np.pi  # the start's winding
    sig_theta = np.array([0.0] + [float(np.sqrt(max(C[lab[f"stage{k - 1}.wz"], lab[f"stage{k - 1}.wz"]], 0.0)))
                                  for k in range(1, K)])
    return theta, sig_theta


def _position_rms(resid):
    """(RMS px over all corners, RMS px per position) of per-position residuals (n_k, 2)."""
    n_all = sum(len(r) for r in resid)
    rms = float(np.sqrt(sum(float(np.sum(r**2)) for r in resid) / n_all))
    per = np.array([float(np.sqrt(np.mean(np.sum(r**2, 1)))) for r in resid])
    return rms, per


def _encoder_angles(angle_deg, angle_sigma_deg: float, K: int):
    """Encoder angles relative to position 0 (K,) deg, or None without encoder angles;
    ValueError for a wrong count, non-finite angles or a non-positive sigma."""
    if angle_deg is None:
        return None
    angle_deg = np.asarray(angle_deg, np.float64).ravel()
    if angle_deg.shape != (K,) or not np.all(np.isfinite(angle_deg)):
        raise ValueError(f"angle_deg must hold {K} finite angles (one per position), got "
                         f"{angle_deg.shape[0]}.")
    if not angle_sigma_deg > 0:
        raise ValueError(f"angle_sigma_deg must be positive, got {angle_sigma_deg}.")
    return angle_deg - angle_deg[0]


def _pose_blocks(K: int, bridge: bool) -> tuple:
    """The problem's parameter blocks by name (`BundleProblem.pose_blocks`): stage j is
    position j + 1 (position 0 is the axis frame itself)."""
    return (("board", 1), ("axis", 1)) + ((("stage", K - 1),) if K > 1 else ()) + (
        (("watcher_from_large", 1), ("mounted_from_watcher", 1)) if bridge else ())


def _bridge_blocks(bridge, model: str, params, names, K: int, sigma_px: float, image_camera,
                   points, obs_px, obs_img, obs_pt):
    """Niu et al.'s bridge (`calibrate_axis`'s `bridge`) added to the problem: blocks L =
    watcher_from_large (image K + 1) and T = mounted_from_watcher (image K + 2) started from the
    PnP poses of the large board, the mounted camera's intrinsics as group 1, the large board's
    corners as points observed by this camera at position 0, and the mounted camera's views as a
    `MountedReprojectionTerm`. Returns ([R_L, R_T], [t_L, t_T], intrinsics, image_camera,
    points, obs_px, obs_img, obs_pt, the term)."""
    n_board = len(points)
    wl, ml, mcal = bridge
    mmodel, mparams, _, _ = _calibration(mcal)
    if mmodel != model:
        raise ValueError(f"the mounted camera's model {mmodel} differs from the watching camera's "
                         f"{model}; calibrate both with one model.")
    (RL,), (tL,) = board_poses(model, params, [wl])
    ml0 = next((v for v in ml if v.image == names[0]), ml[0]) if isinstance(ml, (list, tuple)) else ml
    (RM,), (tM,) = board_poses(model, mparams, [ml0])
    RT, tT = RM @ RL.T, tM - RM @ RL.T @ tL  # mounted_from_watcher = M inv(L)
    intrinsics = np.stack([params, mparams])
    image_camera = np.concatenate([image_camera, [0, 1]])
    lobj = np.asarray(wl.object_points, np.float64)
    points = np.concatenate([points, lobj])
    obs_px = np.concatenate([obs_px, np.asarray(wl.pixels, np.float64)])
    obs_img = np.concatenate([obs_img, np.full(len(lobj), K + 1)])
    obs_pt = np.concatenate([obs_pt, n_board + np.arange(len(lobj))])
    # the mounted camera's views of the large board: one (position 0) or one per position,
    # named as the positions
    mviews = list(ml) if isinstance(ml, (list, tuple)) else [ml]
    pos = {n: k for k, n in enumerate(names)}
    ks = [0] if len(mviews) == 1 and not isinstance(ml, (list, tuple)) else []
    for v in mviews[len(ks):]:
        if v.image not in pos:
            raise ValueError(f"mounted camera's large-board view {v.image!r} names no position "
                             f"(positions: {', '.join(names[:4])}, ...).")
        ks.append(pos[v.image])
    if 0 not in ks:
        raise ValueError("the mounted camera's large-board views must include position 0 "
                         f"({names[0]}), where the watching camera saw the large board.")
    mpx = np.concatenate([np.asarray(v.pixels, np.float64) for v in mviews])
    mobj = np.concatenate([np.asarray(v.object_points, np.float64) for v in mviews])
    kk = np.concatenate([np.full(len(v.pixels), k) for v, k in zip(mviews, ks)])
    nm = len(mpx)
    term = MountedReprojectionTerm(
        pixels=jnp.asarray(mpx), points=jnp.asarray(mobj), weight=jnp.full(nm, 1.0 / sigma_px),
        theta_img=jnp.asarray(np.where(kk > 0, 1 + kk, AXIS), jnp.int32),
        has_theta=jnp.asarray((kk > 0).astype(np.float64)),
        t_img=jnp.full(nm, K + 2, jnp.int32), l_img=jnp.full(nm, K + 1, jnp.int32))
    return [RL, RT], [tL, tT], intrinsics, image_camera, points, obs_px, obs_img, obs_pt, term


def _axis_posterior(result, Rf, tf, R0):
    """The adjusted axis (direction (3,), closest point to the camera centre (3,) m) with the
    covariances of the direction and the point, plus the solve's covariance labels and matrix."""
    # the axis and its posterior: propagate the A block's (omega, t) covariance (omega: the
    # solver's increment about the start rotation, R = exp(omega) R0) through
    # (direction, point) = (R_A^T e_z, closest point of -R_A^T t_A)
    rot_a = np.asarray(so3.log(jnp.asarray(Rf[AXIS] @ R0[AXIS].T)))

    def axis_of(z):
        Ra = so3.exp(z[:3]) @ jnp.asarray(R0[AXIS])
        d = Ra[2]
        c = -Ra.T @ z[3:]
        return jnp.concatenate([d, c - jnp.dot(c, d) * d])

    z = jnp.concatenate([jnp.asarray(rot_a), jnp.asarray(tf[AXIS])])
    dp = np.asarray(axis_of(z))
    J = np.asarray(jax.jacfwd(axis_of)(z))
    cov = result.camera_covariance()
    lab = {name: i for i, name in enumerate(cov["labels"])}
    C = np.asarray(cov["cov"])
    ia = [lab[f"axis.{n}"] for n in ("wx", "wy", "wz", "tx", "ty", "tz")]
    Cdp = J @ C[np.ix_(ia, ia)] @ J.T
    return dp, Cdp[:3, :3], Cdp[3:, 3:], lab, C


def _mounted_axis(result, Rf, tf, R0, K, lab, C) -> dict:
    """The axis in the mounted camera's frame: direction R_T R_A^T e_z and the point closest to
    the mounted camera's centre, from blocks A (axis_from_watcher) and T (mounted_from_watcher)
    with their joint posterior covariance; the angle to its optical axis with its sigma."""
    iT = K + 2
    zs = []
    for i in (AXIS, iT):
        zs.append(np.concatenate([np.asarray(so3.log(jnp.asarray(Rf[i] @ R0[i].T))), tf[i]]))
    z = jnp.asarray(np.concatenate(zs))

    def f(z):
        Ra = so3.exp(z[:3]) @ jnp.asarray(R0[AXIS])
        RT = so3.exp(z[6:9]) @ jnp.asarray(R0[iT])
        d = RT @ Ra[2]
        c = RT @ (-Ra.T @ z[3:6]) + z[9:12]  # a point of the axis, mounted frame
        p = c - jnp.dot(c, d) * d
        ang = jnp.arctan2(jnp.linalg.norm(jnp.cross(d, jnp.array([0.0, 0.0, 1.0]))), jnp.abs(d[2]))
        return jnp.concatenate([d, p, ang[None]])

    v = np.asarray(f(z))
    J = np.asarray(jax.jacfwd(f)(z))
    idx = [lab[f"{b}.{n}"] for b in ("axis", "mounted_from_watcher")
           for n in ("wx", "wy", "wz", "tx", "ty", "tz")]
    Cv = J @ C[np.ix_(idx, idx)] @ J.T
    RT = Rf[iT]
    return {"direction": v[:3].tolist(), "point_m": v[3:6].tolist(),
            "sigma_direction_deg": float(np.degrees(np.sqrt(max(np.trace(Cv[:3, :3]), 0.0)))),
            "sigma_point_m": np.sqrt(np.maximum(np.diag(Cv[3:6, 3:6]), 0.0)).tolist(),
            "angle_to_optical_axis_deg": float(np.degrees(v[6])),
            "sigma_angle_to_optical_axis_deg": float(np.degrees(np.sqrt(max(Cv[6, 6], 0.0)))),
            "mounted_from_watcher": {"quat_wxyz": so3_np.quat_from_matrix(RT).tolist(),
                                     "translation_m": tf[iT].tolist()},
            "cov_direction_rad2": Cv[:3, :3].tolist(),
            "frame": "mounted camera (x right, y down, z along its optical axis), m, at position 0"}


def heldout_rms_px(model, params, direction, point_m, board0_R, board0_t, views, angle_deg) -> float:
    """Reprojection RMS (px) of held-out positions predicted from an axis, the board pose at
    position 0 and the positions' stage angles (deg, relative to position 0)."""
    R, t = predict_board_poses(direction, point_m, board0_R, board0_t, angle_deg)
    resid = _pixels_per_position(model, params, R, t, views)
    return float(np.sqrt(sum(float(np.sum(r**2)) for r in resid) / sum(len(r) for r in resid)))
