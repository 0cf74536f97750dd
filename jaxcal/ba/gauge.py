"""Datum (gauge) analysis on the host: which pose components a gauge holds, and whether the
constraints of a controlled network fix all 7 similarity degrees of freedom.

Pure numpy, run once per solve by `plan.analyze`. Masks are (n_img, 6) over each image's
(omega_x, omega_y, omega_z, t_x, t_y, t_z) unknowns: 1 free, 0 held.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry.so3_np import matrix_from_quat as _matrix_from_quat
from .config import Gauge

_DOF_NAMES = ("translation X", "translation Y", "translation Z", "rotation about X",
              "rotation about Y", "rotation about Z", "scale")


@dataclasses.dataclass(frozen=True)
class GaugeMasks:
    """What a gauge holds: `solve` (the solve's pose mask), `covariance` (the mask under which
    the posterior covariance is computed; it always fixes a datum), `similarity_to_initial`
    (inner constraints: map the solution back to minimum norm) and `dof_left` (gauge DOF the
    solve leaves to LM damping: 7 for Gauge.free, else 0)."""

    solve: np.ndarray
    covariance: np.ndarray
    similarity_to_initial: bool
    dof_left: int


def projection_centres(quat_wxyz, translation) -> np.ndarray:
    """C = -R^T t (n, 3) of cam_from_world poses."""
    q = np.asarray(quat_wxyz, float)
    R = _matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))
    return -np.einsum("nji,nj->ni", R, np.asarray(translation, float))


def similarity_rank(constrained_points, fixed_image_centres) -> tuple[int, np.ndarray]:
    """Rank (0..7) of the similarity transformations' action on constrained points (GCPs,
    fixed points, position priors) and fixed images (centre and rotation); plus the null
    space (7, 7 - rank) in (t, omega, s) coordinates."""
    rows = []

    def point_rows(X):
        for x in X:  # dX = t + omega x X + s X for the generators (t, omega, s)
            A = np.zeros((3, 7))
            A[:, :3] = np.eye(3)
            A[:, 3:6] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
            A[:, 6] = x
            rows.append(A)

    for X in constrained_points:
        point_rows(np.asarray(X, float).reshape(-1, 3))
    for c in np.asarray(fixed_image_centres, float).reshape(-1, 3):
        point_rows(c[None])
        A = np.zeros((3, 7))
        A[:, 3:6] = np.eye(3)
        rows.append(A)
    if not rows:
        return 0, np.eye(7)
    A = np.concatenate(rows)
    scale = np.linalg.norm(A, axis=0)  # normalised columns: the rank test is unit-free
    A = A / np.where(scale > 0, scale, 1.0)
    if A.shape[0] < 7:  # at least 7 rows, so that vt spans all 7 generators (the null space too)
        A = np.vstack([A, np.zeros((7 - A.shape[0], 7))])
    _, s, vt = np.linalg.svd(A, full_matrices=False)  # no U: it is 3n x 3n for n points
    tol = max(A.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0) * 1e6
    rank = int(np.sum(s > tol))
    return rank, (vt[rank:].T if rank < 7 else np.zeros((7, 0)))


def describe_null(null) -> str:
    return ", ".join(n for j, n in enumerate(_DOF_NAMES) if np.linalg.norm(null[j]) > 1e-6)


def _hold_first_pose_and_scale(mask, problem, centres, img0, img1):
    """Hold the pose of img0 and the translation component of img1 that a scale change about
    the first centre moves most (dt/ds = t_1 + R_1 C_0): a linear minimal constraint."""
    mask[img0] = 0.0
    R1 = _matrix_from_quat(np.asarray(problem.quat_wxyz[img1:img1 + 1], float))[0]
    dts = np.asarray(problem.translation[img1], float) + R1 @ centres[img0]
    if np.linalg.norm(dts) == 0:
        raise ValueError(f"Gauge: images {img0} and {img1} share a projection centre; "
                         "pick another scale_image.")
    mask[img1, 3 + int(np.argmax(np.abs(dts)))] = 0.0


def gauge_masks(problem, gauge: Gauge, method: str, image_free, point_free, gcp_ok,
                pos_ok) -> GaugeMasks:
    """The pose masks of `gauge` for `problem` (see GaugeMasks). image_free / point_free:
    (n_img,) / (n_pt,) bool from Refine; gcp_ok / pos_ok: usable GCPs / position priors
    (bool arrays or None). Raises ValueError when a controlled datum is undefined."""
    n_img = problem.num_images
    centres = projection_centres(problem.quat_wxyz, problem.translation)
    solve_mask = np.ones((n_img, 6))
    cov_mask = np.ones((n_img, 6))
    if gauge.kind not in ("controlled", "first_pose_and_scale", "inner", "free"):
        raise ValueError(f"Gauge(kind={gauge.kind!r}) must be controlled, first_pose_and_scale, "
                         "inner or free.")
    if gauge.kind == "controlled":
        fixed_imgs = np.flatnonzero(~image_free)
        pts = [np.asarray(problem.points, float)[~point_free]]
        if gcp_ok is not None:
            pts.append(np.asarray(problem.gcp_xyz, float)[gcp_ok])
        if pos_ok is not None:
            pts.append(np.asarray(problem.position_prior_xyz, float)[pos_ok])
        rank, null = similarity_rank(pts, centres[fixed_imgs])
        if rank < 7:
            n_g = int(gcp_ok.sum()) if gcp_ok is not None else 0
            n_p = int(pos_ok.sum()) if pos_ok is not None else 0
            raise ValueError(
                "Gauge.controlled(): the datum is undefined; the constraints leave "
                f"{7 - rank} of 7 similarity DOF free ({describe_null(null)}). Found {n_g} "
                f"usable GCPs (free points with finite gcp_sigma), {n_p} camera-position priors, "
                f"{int((~point_free).sum())} fixed points, {len(fixed_imgs)} fixed images. "
                "Add >= 3 non-collinear GCPs or position priors (BundleProblem.gcp_* / "
                "position_prior_*), fix known points, or choose Gauge.first_pose_and_scale() / "
                "Gauge.inner() for a free network.")
        return GaugeMasks(solve_mask, solve_mask.copy(), False, 0)
    img0, img1 = int(gauge.image), int(gauge.scale_image)
    if not (0 <= img0 < n_img and 0 <= img1 < n_img) or img0 == img1:
        raise ValueError(f"Gauge(image={img0}, scale_image={img1}) must be two different images "
                         f"in 0..{n_img - 1}.")
    _hold_first_pose_and_scale(cov_mask, problem, centres, img0, img1)
    if gauge.kind == "first_pose_and_scale":
        return GaugeMasks(cov_mask.copy(), cov_mask, False, 0)
    if gauge.kind == "inner":
        # solved with the first pose and scale held, then moved by the similarity that maps
        # the solution onto the initial points and centres (minimum norm to first order)
        return GaugeMasks(cov_mask.copy(), cov_mask, True, 0)
    if method == "gn":
        raise ValueError("Gauge.free() leaves the normal equations singular; Gauss-Newton "
                         "(SolveOptions(method='gn')) needs Gauge.controlled(), "
                         "first_pose_and_scale() or inner().")
    return GaugeMasks(solve_mask, cov_mask, False, 7)
