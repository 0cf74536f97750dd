"""The joint adjustment of a camera rig: one `jaxcal.ba.solve` with a `RigReprojection` term.

Layout of the BundleProblem (see `jaxcal.rig.term`): parameter blocks "sensor" (pose rows
0..C-1, the cameras' sensor_from_rig) and "frame" (rows C..C+F-1, the frames'
rig_from_board; `BundleProblem.pose_blocks`); intrinsic group c is camera c.
The board corners are fixed points (the datum, `Gauge.controlled()`); the reference camera's
block is held at the identity. The problem's own reprojection term holds one observation of
weight 0 (sigma inf: no information), since a BundleProblem needs one.

Covariance: the solver's posterior sigma0^2 (J^T J)^-1 with sigma0^2 = sum r^2 / redundancy
(redundancy = 2 n_obs - free unknowns), as OpenCV's calibrateCameraExtended scales its own.
Rotation sigmas are of the left increment omega (rad), R = exp(omega) R: about the axes of the
frame the pose maps into (the sensor's for sensor_from_rig).
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import numpy as np

from ..runtime.x64 import require_x64
from ..camera import get_model
from ..geometry import so3_np
from .term import BaselinePrior, RigReprojection

OBS_BUCKET = 512  # rows are padded to a multiple of this (weight 0) to share compilations
RIG_FTOL = 1e-12  # a rig is tiny; converge as tightly as cv2.stereoCalibrate with strict criteria


@dataclasses.dataclass
class RigObservations:
    """Corner k: board point `points[k]` (m) seen by camera `camera[k]` in frame `frame[k]` at
    `pixels[k]` (px, OpenCV convention), isotropic `sigma_px[k]` (inf: no weight)."""

    camera: np.ndarray  # (n,) int
    frame: np.ndarray  # (n,) int
    points: np.ndarray  # (n, 3)
    pixels: np.ndarray  # (n, 2)
    sigma_px: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.camera)


@dataclasses.dataclass
class RigSolution:
    """Adjusted rig. Rotations are 3x3 matrices; `covariance` over `labels` (free unknowns in
    the solver's order: per free block (wx, wy, wz, tx, ty, tz), then per camera its free
    intrinsics) includes sigma0^2."""

    model: str
    intrinsics: np.ndarray  # (C, P)
    sensor_from_rig_R: np.ndarray  # (C, 3, 3)
    sensor_from_rig_t: np.ndarray  # (C, 3)
    rig_from_board_R: np.ndarray  # (F, 3, 3)
    rig_from_board_t: np.ndarray  # (F, 3)
    residuals: np.ndarray  # (n, 2) projected - observed, px
    rms_px: float
    sigma0: float
    covariance: np.ndarray | None
    labels: list
    summary: object  # jaxcal.ba.Summary
    num_cameras: int

    def cam_from_board(self, c: int, f: int) -> tuple[np.ndarray, np.ndarray]:
        R = self.sensor_from_rig_R[c] @ self.rig_from_board_R[f]
        return R, self.sensor_from_rig_R[c] @ self.rig_from_board_t[f] + self.sensor_from_rig_t[c]

    def block_covariance(self, block: int) -> np.ndarray:
        """(6, 6) covariance of pose block `block` (omega, t); zeros for a held block."""
        out = np.zeros((6, 6))
        if self.covariance is None:
            return out
        C = self.num_cameras
        name = f"sensor{block}" if block < C else f"frame{block - C}"
        names = [f"{name}.{n}" for n in ("wx", "wy", "wz", "tx", "ty", "tz")]
        idx = [self.labels.index(n) if n in self.labels else -1 for n in names]
        ok = [i for i, j in enumerate(idx) if j >= 0]
        jj = [idx[i] for i in ok]
        out[np.ix_(ok, ok)] = self.covariance[np.ix_(jj, jj)]
        return out

    def extrinsic_sigmas(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """(sigma of omega (3,) rad, sigma of t (3,) m) of camera c's sensor_from_rig."""
        s = np.sqrt(np.clip(np.diag(self.block_covariance(c)), 0, None))
        return s[:3], s[3:]


def _quat(R) -> np.ndarray:
    return so3_np.quat_from_matrix(R)  # numpy: eager jnp would dispatch a kernel per call here


def adjust_rig(model: str, intrinsics, sensor_from_rig, rig_from_board, obs: RigObservations, *,
               fix_intrinsics=False, fixed_cameras=(), fixed_sensors=(), reference: int = 0,
               baseline_priors=(), max_steps: int = 100, covariance: bool = True):
    """Jointly adjust intrinsics and rig extrinsics (board points fixed).

    Args:
        model: camera model name (one for all cameras).
        intrinsics: (C, P) initial parameters in the model's order.
        sensor_from_rig: (R (C, 3, 3), t (C, 3)); camera `reference` is held as given
            (normally the identity: it defines the rig frame).
        rig_from_board: (R (F, 3, 3), t (F, 3)) per frame.
        obs: the corners (RigObservations).
        fix_intrinsics: True (all held, OpenCV's CALIB_FIX_INTRINSIC), False (all free) or a
            tuple of parameter names held in every camera.
        fixed_cameras: cameras whose intrinsics are held entirely.
        fixed_sensors: further cameras whose sensor_from_rig is held (known mounting).
        baseline_priors: ((camera_a, camera_b, distance_m, sigma_m), ...) measured lever arms.
    Returns:
        (RigSolution, jaxcal.ba.BundleResult). A failed solve is reported in
        `summary.termination` (never raised), so callers must check `summary.success`.
    """
    from .. import ba

    require_x64()
    m = get_model(model)
    K = np.asarray(intrinsics, np.float64).reshape(-1, m.num_params)
    C = len(K)
    Rs, ts = (np.asarray(a, np.float64) for a in sensor_from_rig)
    Rf, tf = (np.asarray(a, np.float64) for a in rig_from_board)
    F = len(Rf)
    cam = np.asarray(obs.camera, np.int64)
    frm = np.asarray(obs.frame, np.int64)
    pts = np.asarray(obs.points, np.float64)
    pix = np.asarray(obs.pixels, np.float64)
    sig = np.ones(len(cam)) if obs.sigma_px is None else np.asarray(obs.sigma_px, np.float64)
    w = np.where(np.isfinite(sig), 1.0 / sig, 0.0)
    n_real = len(cam)
    # pad the rows to a multiple of OBS_BUCKET (copies of row 0 with weight 0), so that sessions
    # of similar size share one compiled solve (the compile key includes the term's shapes)
    pad = (-n_real) % OBS_BUCKET
    if pad and n_real:
        cam, frm = np.append(cam, np.full(pad, cam[0])), np.append(frm, np.full(pad, frm[0]))
        pts, pix = np.concatenate([pts, np.repeat(pts[:1], pad, 0)]), np.concatenate([pix, np.repeat(pix[:1], pad, 0)])
        w = np.append(w, np.zeros(pad))
    # datum: the distinct board points, held; plus one point 1 m ahead of the reference for
    # the problem's single zero-weight observation
    board = np.unique(np.round(pts, 12), axis=0)
    points = np.concatenate([board, [[0.0, 0.0, 1.0]]])
    fx, fy, cx, cy = _pinhole(m, K[reference])
    problem = ba.BundleProblem(
        model=m.name, intrinsics=K, image_camera=np.concatenate([np.arange(C), np.zeros(F, int)]),
        quat_wxyz=np.concatenate([_quat(Rs), _quat(Rf)]), translation=np.concatenate([ts, tf]),
        points=points, obs_pixels=np.array([[cx, cy]]), obs_image=np.array([reference]),
        obs_point=np.array([len(board)]), obs_sigma_px=np.array([np.inf]),
        camera_sizes=None, pose_blocks=(("sensor", C), ("frame", F)))
    term = RigReprojection(pixels=jnp.asarray(pix), points=jnp.asarray(pts), weight=jnp.asarray(w),
                           sensor=jnp.asarray(cam, jnp.int32), group=jnp.asarray(cam, jnp.int32),
                           frame=jnp.asarray(C + frm, jnp.int32))
    # the lever-arm term is always there (rows padded to a multiple of 4 with weight 0), so
    # rigs with and without a measured baseline share one compiled solve
    rows = [(int(a), int(b), float(d), 1.0 / float(s)) for a, b, d, s in baseline_priors]
    other = 1 if reference == 0 else 0
    rows += [(reference, other, 0.0, 0.0)] * ((-len(rows)) % 4 if rows else 4)
    a, b, d, wb = (np.array(x) for x in zip(*rows))
    terms = [term, BaselinePrior(a=jnp.asarray(a, jnp.int32), b=jnp.asarray(b, jnp.int32),
                                 distance=jnp.asarray(d, jnp.float64), weight=jnp.asarray(wb, jnp.float64))]
    if fix_intrinsics is True:
        intr = ()
    elif fix_intrinsics is False or not fix_intrinsics:
        intr = "all"
    else:
        held = set(fix_intrinsics)
        intr = tuple(n for n in m.param_names if n not in held)
    fixed_imgs = tuple(sorted({int(reference), *(int(c) for c in fixed_sensors)}))
    refine = ba.Refine(intrinsics=intr, fixed_cameras=tuple(int(c) for c in fixed_cameras),
                       points=False, fixed_images=fixed_imgs)
    opts = ba.SolveOptions(max_steps=max_steps, ftol=RIG_FTOL, xtol=1e-14, gtol=1e-14,
                           covariance=covariance)
    result = ba.solve(problem, refine=refine, gauge=ba.Gauge.controlled(), options=opts,
                      throw=False, terms=tuple(terms))
    out = result.problem
    q = np.asarray(out.quat_wxyz, np.float64)
    R = so3_np.matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))
    t = np.asarray(out.translation, np.float64)
    Kout = np.asarray(out.intrinsics, np.float64)
    cam, frm, pts, pix, w = cam[:n_real], frm[:n_real], pts[:n_real], pix[:n_real], w[:n_real]
    res = project_rig(m.name, Kout, R[:C], t[:C], R[C:], t[C:], cam, frm, pts) - pix
    used = w > 0
    rms = float(np.sqrt(np.sum(res[used] ** 2) / max(int(used.sum()), 1)))
    cov, labels = None, []
    s = result.summary
    if covariance and result._cov is not None:
        cc = result.camera_covariance()
        cov, labels = np.asarray(cc["cov"]), list(cc["labels"])
    sol = RigSolution(m.name, Kout, R[:C], t[:C], R[C:], t[C:], res, rms,
                      float("nan") if s.sigma0 is None else float(s.sigma0), cov, labels, s, C)
    return sol, result


def _pinhole(m, p):
    fx = p[m.index(m.focal_names[0])]
    fy = p[m.index(m.focal_names[-1])]
    cx, cy = (p[m.index(n)] for n in m.principal_point_names)
    return fx, fy, cx, cy


def project_rig(model, intrinsics, Rs, ts, Rf, tf, camera, frame, points) -> np.ndarray:
    """Pixels (n, 2) of board `points` seen by `camera` in `frame` (numpy in, numpy out)."""

    R = np.einsum("nij,njk->nik", Rs[camera], Rf[frame])
    t = np.einsum("nij,nj->ni", Rs[camera], tf[frame]) + ts[camera]
    pc = np.einsum("nij,nj->ni", R, points) + t
    params = np.asarray(intrinsics, np.float64)[np.asarray(camera)]
    return np.asarray(_projector(get_model(model).name)(params, pc))


@functools.cache
def _projector(model: str):
    """jit-compiled (params (n, P), points_cam (n, 3)) -> pixels (n, 2) (one compile per shape)."""
    import jax

    m = get_model(model)
    return jax.jit(jax.vmap(lambda th, p: m.project(th, p)[0]))
