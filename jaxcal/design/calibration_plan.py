"""Calibration-session planning: how well will a planned set of board poses determine each
intrinsic, which pose to take next, where the sensor is covered, which board suits the field
of view and working distance.

Prediction. For a planar-target calibration (board points fixed, one 6-DOF pose per view, one
intrinsic group, isotropic corner noise sigma px), the posterior covariance of the free
intrinsics at the planned geometry is sigma^2 (J^T J)^-1, intrinsic block, J the Jacobian of
the reprojections over intrinsics and poses. `predict` computes it with the jaxcal bundle
adjuster itself: `jaxcal.ba.solve` on the noise-free BundleProblem of the plan (board corners
held, `Gauge.controlled()`, observation sigma = the noise), which starts and stays at the truth;
its covariance is scaled by the a-posteriori sigma0 of that (zero-residual) solve, so the
a-priori one is `camera_covariance() / sigma0^2` (exact up to rounding: both carry the same
sigma0^2 factor). Noise-free data make the prediction a function of the geometry alone.

Next-best pose. Views share only the intrinsics, so each view's information about them is its
Schur complement S_v = Ji^T Ji - Ji^T Jp (Jp^T Jp)^-1 Jp^T Ji (its pose eliminated), and the
plan's intrinsic covariance is sigma^2 (sum_v S_v)^-1; a candidate pose c is scored by the
objective at (S_plan + S_c)^-1 without re-solving (`view_information`, jacfwd Jacobians).

Objectives: "image_rms" (default): the RMS over a 16x12 grid of the frame of the pixel
uncertainty that the intrinsic covariance causes for a fixed ray (px; sqrt(trace(G C G^T)/n),
G = d pixel / d intrinsics): one number in pixels that weighs f, c and distortion by their
effect on the image. "sigma:NAME": the predicted sigma of one parameter.

Poses are cam_from_board (p_cam = R p_board + t, metres). A planned pose is given by the pixel
its board centre is seen at, the distance along that ray and tilts about the board's x and y
axes (deg) and a roll; `default_poses` builds the guide's pattern: centre, corners and edges
of the frame, near and far, tilted 30-40 degrees about both axes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..calib.checkerboard import Board, parse_size
from ..camera import get_model, img_from_cam

# Poses and the board / coverage checks live in their own modules; their public names (and the
# pose helpers the tests use) stay importable from here.
from .plan_board import board_recommendation as board_recommendation
from .plan_board import coverage as coverage
from .plan_board import write_coverage_png as write_coverage_png
from .plan_poses import EDGE_MARGIN_FRACTION as EDGE_MARGIN_FRACTION
from .plan_poses import PlannedPose as PlannedPose
from .plan_poses import _project_all
from .plan_poses import _ray as _ray
from .plan_poses import candidate_poses as candidate_poses
from .plan_poses import default_poses as default_poses
from .plan_poses import in_view as in_view
from .plan_poses import place as place
from .plan_poses import pose_matrix as pose_matrix
from .plan_poses import read_poses as read_poses


@dataclasses.dataclass
class CalibrationPlan:
    """A planned session: camera (model, params at which the prediction is made), board and
    poses (cam_from_board rotations (n, 3, 3), translations (n, 3))."""

    model: str
    params: np.ndarray
    width: int
    height: int
    board: Board
    labels: list[str]
    rotation: np.ndarray
    translation: np.ndarray
    noise_px: float = 0.2
    fix: tuple[str, ...] = ()
    poses: list[PlannedPose] | None = None
    notes: list[str] = dataclasses.field(default_factory=list)

    @property
    def num_views(self) -> int:
        return len(self.labels)

    def free_names(self) -> list[str]:
        m = get_model(self.model)
        return [n for n in m.param_names if n not in self.fix]

    def pixels(self) -> np.ndarray:
        """(n_views, n_points, 2) noise-free corner pixels (OpenCV convention)."""
        return np.asarray(_project_all(get_model(self.model), jnp.asarray(self.params),
                                       jnp.asarray(self.rotation), jnp.asarray(self.translation),
                                       jnp.asarray(self.board.object_points())))


# ----------------------------------------------------------------------------- camera, target


def camera_params(width: int, height: int, *, focal_px: float | None = None,
                  fov_deg: float | None = None, model: str = "OPENCV") -> np.ndarray:
    """The model's parameters for a centred camera without distortion: focal from `focal_px`
    or the horizontal field of view `fov_deg`; principal point at the frame centre (OpenCV
    convention: ((w - 1) / 2, (h - 1) / 2))."""
    if (focal_px is None) == (fov_deg is None):
        raise ValueError("give exactly one of --focal-px F or --fov-deg D.")
    if focal_px is not None and not (math.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"--focal-px must be positive, got {focal_px}.")
    if fov_deg is not None and not (0 < fov_deg < 180):
        raise ValueError(f"--fov-deg must lie in (0, 180) degrees (horizontal), got {fov_deg}.")
    if width < 16 or height < 16:
        raise ValueError(f"--camera WxH must be at least 16x16 px, got {width}x{height}.")
    f = focal_px if focal_px is not None else 0.5 * width / math.tan(math.radians(fov_deg) / 2)
    m = get_model(model)
    p = np.asarray(m.initial_params(width, height, f), np.float64).copy()
    for n, v in zip(m.principal_point_names, ((width - 1) / 2, (height - 1) / 2)):
        p[m.index(n)] = v
    return p


def parse_target(text: str) -> Board:
    """'chessboard:9x6:0.025' (pattern:inner corners or circles:square m), 'charuco:5x7:0.04:0.03'
    (pattern:squares:square m:marker m[:dictionary]) or the path of a `jaxcal target` sidecar
    (.json)."""
    if str(text).lower().endswith(".json"):
        from .target import board_from_sidecar

        try:
            return board_from_sidecar(text)
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"--target {text}: not a readable `jaxcal target` sidecar ({e}).") from None
    parts = str(text).split(":")
    try:
        pattern = parts[0]
        if pattern == "charuco":
            sx, sy = parse_size(parts[1], "--target squares")
            return Board("charuco", sx - 1, sy - 1, float(parts[2]), float(parts[3]),
                         parts[4] if len(parts) > 4 else "DICT_6X6_250")
        cols, rows = parse_size(parts[1], "--target size")
        return Board(pattern, cols, rows, float(parts[2]))
    except (IndexError, ValueError) as e:
        raise ValueError(f"--target must look like chessboard:9x6:0.025 (inner corners, square m), "
                         f"charuco:5x7:0.04:0.03 (squares, square m, marker m) or board.json from "
                         f"`jaxcal target`; got {text!r} ({e}).") from None


# ----------------------------------------------------------------------------- the plan


def make_plan(model: str, params, width: int, height: int, board: Board, poses: list[PlannedPose], *,
              noise_px: float = 0.2, fix=(), place_poses: bool = True) -> CalibrationPlan:
    """Poses (placed in view when `place_poses`, else checked) -> a CalibrationPlan.

    Raises ValueError for a pose whose board cannot be seen whole (label, and what to change),
    fewer than 3 poses, a non-positive noise or unknown `fix` names."""
    m = get_model(model)
    params = np.asarray(params, np.float64)
    if not (math.isfinite(noise_px) and noise_px > 0):
        raise ValueError(f"--noise-px must be positive, got {noise_px}.")
    for n in fix:
        try:
            m.index(n)
        except ValueError as e:
            raise ValueError(f"--fix: {e}") from None
    if len(poses) < 3:
        raise ValueError(f"a calibration needs at least 3 poses, the plan has {len(poses)}.")
    Rs, ts, used, notes = [], [], [], []
    for p in poses:
        if place_poses:
            got = place(m.name, params, width, height, board, p)
            if got is None:
                raise ValueError(f"pose {p.label}: the board ({board.describe()}) does not fit the "
                                 f"{width}x{height} frame even at {3 * p.distance_m:.3g} m; use a "
                                 f"smaller board or a longer --distance.")
            q, R, t = got
            if abs(q.distance_m - p.distance_m) > 1e-9 or abs(q.u - p.u) > 0.5 or abs(q.v - p.v) > 0.5:
                notes.append(f"{p.label}: moved to ({q.u:.0f}, {q.v:.0f}) px at {q.distance_m:.3g} m to keep "
                             f"the whole board in view")
        else:
            q = p
            R, t = pose_matrix(m.name, params, board, p)
            if not in_view(m.name, params, width, height, board, R, t):
                raise ValueError(f"pose {p.label}: the board is not wholly in view of the {width}x{height} "
                                 f"frame (u {p.u:g}, v {p.v:g}, {p.distance_m:g} m); move it in or further away.")
        Rs.append(R)
        ts.append(t)
        used.append(q)
    return CalibrationPlan(m.name, params, int(width), int(height), board, [p.label for p in used],
                           np.array(Rs), np.array(ts), float(noise_px), tuple(fix), used, notes)


# ----------------------------------------------------------------------------- prediction


def bundle_problem(plan: CalibrationPlan, pixels=None):
    """The plan as a BundleProblem: board corners as points (held by the solve), one image per
    pose, observations at `pixels` (default: the noise-free projections) with sigma = noise."""
    from .. import ba
    from ..geometry import so3_np

    n_v, n_p = plan.num_views, plan.board.num_points
    pix = plan.pixels() if pixels is None else np.asarray(pixels, np.float64)
    return ba.BundleProblem(
        model=plan.model, intrinsics=np.asarray(plan.params, np.float64)[None],
        image_camera=np.zeros(n_v, np.int64), quat_wxyz=so3_np.quat_from_matrix(plan.rotation),
        translation=np.asarray(plan.translation, np.float64), points=plan.board.object_points(),
        obs_pixels=pix.reshape(-1, 2), obs_image=np.repeat(np.arange(n_v), n_p),
        obs_point=np.tile(np.arange(n_p), n_v), obs_sigma_px=np.full(n_v * n_p, plan.noise_px),
        camera_sizes=np.array([[plan.width, plan.height]], np.int64))


def solve_plan(plan: CalibrationPlan, pixels=None, *, covariance: bool = True, max_steps: int = 50):
    """`jaxcal.ba.solve` of the plan's calibration (intrinsics but `fix` and all poses free,
    board held): the same adjustment `jaxcal calibrate` makes. Raises ValueError unless it
    converged."""
    from .. import ba
    from ..calib._refine import BA_FTOL

    res = ba.solve(bundle_problem(plan, pixels),
                   refine=ba.Refine(intrinsics=tuple(plan.free_names()), points=False),
                   gauge=ba.Gauge.controlled(),
                   options=ba.SolveOptions(max_steps=max_steps, ftol=BA_FTOL, covariance=covariance),
                   throw=False)
    if res.summary.termination != "converged":
        raise ValueError(f"the plan's calibration adjustment did not converge: {res.summary.brief()}")
    return res


def predict(plan: CalibrationPlan) -> dict:
    """Predicted posterior of the free intrinsics: dict(names, values, sigma, covariance,
    correlation) from `jaxcal.ba.solve` on the noise-free plan (see the module docstring).

    Raises ValueError when the adjustment does not converge or the network is singular (the
    solver's message)."""
    res = solve_plan(plan)
    if res.summary.covariance_warning:  # singular at the solution: no covariance to report
        raise ValueError("the planned poses do not determine the intrinsics (normal matrix singular): "
                         "add tilted views and views near the frame corners.")
    s0 = res.summary.sigma0
    cc = res.camera_covariance()
    if not s0 or not np.isfinite(s0) or s0 * s0 < np.finfo(np.float64).tiny:
        # an exactly zero residual: fall back to the per-view information (same quantity)
        C = plan.noise_px ** 2 * np.linalg.inv(view_information(plan).sum(0))
        how = "per-view information (zero residual)"
    else:
        idx = [i for i, lab in enumerate(cc["labels"]) if lab.startswith("camera0.")]
        # the solve weighs residuals by 1 / sigma_px: its unscaled covariance already carries
        # the noise (noise^2 (J^T J)^-1 of the unweighted J)
        C = np.asarray(cc["cov"])[np.ix_(idx, idx)] / (s0 * s0)
        names = [cc["labels"][i].split(".", 1)[1] for i in idx]
        assert names == plan.free_names(), (names, plan.free_names())
        how = "jaxcal.ba.solve covariance"
    sig = np.sqrt(np.clip(np.diag(C), 0, None))
    corr = C / np.outer(np.where(sig > 0, sig, 1), np.where(sig > 0, sig, 1))
    m = get_model(plan.model)
    names = plan.free_names()
    values = np.array([plan.params[m.index(n)] for n in names])
    return dict(names=names, values=values, sigma=sig, covariance=C, correlation=corr, source=how)


@functools.partial(jax.jit, static_argnums=0)
def _view_jacobians(model, params, rotation, translation, points):
    def f(p, w, dt, R, t):
        Rn = _exp(w) @ R
        pc = points @ Rn.T + (t + dt)
        uv, _ = img_from_cam(model, p, pc)
        return uv.ravel()

    z3 = jnp.zeros(3, params.dtype)
    jac = jax.vmap(lambda R, t: jax.jacfwd(f, argnums=(0, 1, 2))(params, z3, z3, R, t))
    Ji, Jw, Jt = jac(rotation, translation)
    return Ji, jnp.concatenate([Jw, Jt], -1)


def _exp(w):
    from ..geometry import so3

    return so3.exp(w)


def view_information(plan: CalibrationPlan, rotation=None, translation=None) -> np.ndarray:
    """(n_views, k, k) per-view information about the free intrinsics (poses eliminated), in
    units of 1 / noise^2 (multiply the inverse of the sum by noise^2 for the covariance)."""
    m = get_model(plan.model)
    R = plan.rotation if rotation is None else rotation
    t = plan.translation if translation is None else translation
    Ji, Jp = _view_jacobians(m, jnp.asarray(plan.params), jnp.asarray(R), jnp.asarray(t),
                             jnp.asarray(plan.board.object_points()))
    free = [m.index(n) for n in plan.free_names()]
    Ji, Jp = np.asarray(Ji)[:, :, free], np.asarray(Jp)
    A = np.einsum("vrk,vrl->vkl", Ji, Ji)
    B = np.einsum("vrk,vrl->vkl", Ji, Jp)
    P = np.einsum("vrk,vrl->vkl", Jp, Jp)
    return A - B @ np.linalg.solve(P, np.swapaxes(B, 1, 2))


def _image_grid(plan: CalibrationPlan, nx: int = 16, ny: int = 12):
    """Rays of a grid over the frame and G = d pixel / d free intrinsics at those rays:
    (n * 2, k)."""
    from ..calib._refine import unproject

    m = get_model(plan.model)
    u = (np.arange(nx) + 0.5) / nx * plan.width - 0.5
    v = (np.arange(ny) + 0.5) / ny * plan.height - 0.5
    px = np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)
    rays = unproject(m.name, plan.params, px)
    rays = np.concatenate([rays, np.ones((len(rays), 1))], 1) if rays.shape[1] == 2 else rays
    G = jax.jacfwd(lambda p: img_from_cam(m, p, jnp.asarray(rays))[0].ravel())(jnp.asarray(plan.params))
    free = [m.index(n) for n in plan.free_names()]
    return np.asarray(G)[:, free]


def objective_value(plan: CalibrationPlan, C: np.ndarray, objective: str = "image_rms", G=None) -> float:
    """The planning objective for an intrinsic covariance C (free intrinsics, px / model units)."""
    if objective == "image_rms":
        G = _image_grid(plan) if G is None else G
        return float(np.sqrt(np.sum((G @ C) * G) / (G.shape[0] / 2)))  # trace(G C G^T) / n
    if objective.startswith("sigma:"):
        name = objective.split(":", 1)[1]
        names = plan.free_names()
        if name not in names:
            raise ValueError(f"--objective sigma:{name}: {name} is not a free parameter of "
                             f"{plan.model} here; free: {', '.join(names)}.")
        i = names.index(name)
        return float(np.sqrt(C[i, i]))
    raise ValueError(f"--objective must be image_rms or sigma:NAME (e.g. sigma:k1), got {objective!r}.")


def next_best_pose(plan: CalibrationPlan, candidates: list[PlannedPose], objective: str = "image_rms"):
    """The candidate whose addition lowers the objective most. Candidates are placed in view
    as the plan's poses are (`place`: pulled towards the frame centre, then up to 1.5x further
    away); those that never fit are skipped, duplicates after placing counted once. Returns dict(pose, R, t, before, after, ranking [(label, after)])."""
    m = get_model(plan.model)
    S = view_information(plan).sum(0)
    G = _image_grid(plan) if objective == "image_rms" else None
    before = objective_value(plan, plan.noise_px ** 2 * np.linalg.inv(S), objective, G)
    placed, seen = [], set()
    for c in candidates:
        got = place(m.name, plan.params, plan.width, plan.height, plan.board, c, max_distance_factor=1.5)
        if got is None:
            continue
        key = tuple(np.round([got[0].u, got[0].v, 100 * got[0].distance_m, got[0].tilt_x_deg,
                              got[0].tilt_y_deg], 1))
        if key not in seen:  # candidates pulled in onto the same pose count once
            seen.add(key)
            placed.append(got)
    if not placed:
        raise ValueError("no candidate pose shows the whole board; use a smaller board or a longer --distance.")
    Sc = view_information(plan, np.array([p[1] for p in placed]), np.array([p[2] for p in placed]))
    scores = [objective_value(plan, plan.noise_px ** 2 * np.linalg.inv(S + s), objective, G) for s in Sc]
    order = np.argsort(scores)
    best = placed[int(order[0])]
    return dict(pose=best[0], R=best[1], t=best[2], before=before, after=float(scores[order[0]]),
                ranking=[(placed[i][0].label, float(scores[i])) for i in order[:10]],
                num_candidates=len(placed))


# ----------------------------------------------------------------------------- Monte Carlo


def monte_carlo(plan: CalibrationPlan, trials: int = 32, seed: int = 0) -> dict:
    """`trials` simulated calibrations of the planned poses: noise-free corners + Gaussian
    noise of `plan.noise_px`, each adjusted by `jaxcal.ba.solve` (from the truth; one
    compilation for all). Returns dict(trials, names, sigma (sample std of the estimates),
    mean_error, estimates (trials, k))."""
    if trials < 2:
        raise ValueError(f"--montecarlo needs >= 2 trials, got {trials}.")
    rng = np.random.default_rng(seed)
    true_px = plan.pixels()
    m = get_model(plan.model)
    names = plan.free_names()
    idx = [m.index(n) for n in names]
    est = []
    for _ in range(trials):
        noisy = true_px + rng.normal(0.0, plan.noise_px, true_px.shape)
        # covariance on as in `predict`: the same compiled solve (the flag is static)
        res = solve_plan(plan, noisy, covariance=True)
        est.append(np.asarray(res.problem.intrinsics[0])[idx])
    est = np.array(est)
    truth = np.asarray(plan.params)[idx]
    return dict(trials=int(trials), names=names, sigma=est.std(0, ddof=1),
                mean_error=est.mean(0) - truth, estimates=est)


# ----------------------------------------------------------------------------- the command


def plan_calibration(*, width: int, height: int, focal_px: float | None = None,
                     fov_deg: float | None = None, model: str = "OPENCV", target: str | Board,
                     distance: tuple[float, float], poses_csv: str | None = None, noise_px: float = 0.2,
                     fix=(), objective: str = "image_rms", montecarlo: int = 0, seed: int = 0,
                     out: str | Path | None = None, overwrite: bool = False) -> dict:
    """Plan a calibration session and (with `out`) write plan.json, report.md, coverage.png.

    Returns the plan.json dict. Raises ValueError for bad input (what, where, how to fix)."""
    from ..runtime.x64 import require_x64

    require_x64()
    near, far = distance
    if not (near > 0 and far >= near and math.isfinite(far)):
        raise ValueError(f"--distance must be NEAR[:FAR] in metres with 0 < NEAR <= FAR, got {near}:{far}.")
    if not (objective == "image_rms" or objective.startswith("sigma:")):
        raise ValueError(f"--objective must be image_rms or sigma:NAME (e.g. sigma:k1), got {objective!r}.")
    board = parse_target(target) if isinstance(target, str) else target
    params = camera_params(width, height, focal_px=focal_px, fov_deg=fov_deg, model=model)
    if poses_csv:
        poses, placed = read_poses(poses_csv), False
    else:
        poses, placed = default_poses(width, height, (near, far)), True
    plan = make_plan(model, params, width, height, board, poses, noise_px=noise_px, fix=fix,
                     place_poses=placed)
    if objective.startswith("sigma:") and objective[6:] not in plan.free_names():
        raise ValueError(f"--objective {objective}: {objective[6:]} is not a free parameter of {plan.model} "
                         f"here; free: {', '.join(plan.free_names())}.")
    pred = predict(plan)
    obj_val = objective_value(plan, pred["covariance"], objective)
    nb = next_best_pose(plan, candidate_poses(width, height, (near, far)), objective)
    rec = board_recommendation(plan, board, (near, far))
    cov8 = coverage(plan, 8, 6)
    result = dict(
        camera=dict(model=plan.model, width=width, height=height,
                    params=dict(zip(get_model(plan.model).param_names, plan.params.tolist()))),
        target=dict(description=board.describe(), pattern=board.pattern, cols=board.cols, rows=board.rows,
                    square_m=board.square_m, marker_m=board.marker_m, dictionary=board.dictionary),
        distance_m=[near, far], noise_px=noise_px, fixed=list(fix),
        poses=[dict(label=p.label, u_px=p.u, v_px=p.v, distance_m=p.distance_m, tilt_x_deg=p.tilt_x_deg,
                    tilt_y_deg=p.tilt_y_deg, roll_deg=p.roll_deg, rotation=R.tolist(), translation=t.tolist())
               for p, R, t in zip(plan.poses, plan.rotation, plan.translation)],
        pose_notes=plan.notes,
        predicted=dict(names=pred["names"], values=pred["values"].tolist(), sigma=pred["sigma"].tolist(),
                       correlation=pred["correlation"].tolist(), source=pred["source"]),
        objective=dict(name=objective, value=obj_val),
        next_best=dict(label=nb["pose"].label, u_px=nb["pose"].u, v_px=nb["pose"].v,
                       distance_m=nb["pose"].distance_m, tilt_x_deg=nb["pose"].tilt_x_deg,
                       tilt_y_deg=nb["pose"].tilt_y_deg, objective_before=nb["before"],
                       objective_after=nb["after"],
                       reduction_pct=100 * (1 - nb["after"] / nb["before"]),
                       candidates=nb["num_candidates"], ranking=nb["ranking"]),
        board_recommendation=rec,
        coverage=dict(grid="8x6", cells_covered_pct=float(100 * np.mean(cov8 > 0)),
                      counts=cov8.astype(int).tolist()),
    )
    if montecarlo:
        mc = monte_carlo(plan, montecarlo, seed)
        result["montecarlo"] = dict(trials=mc["trials"], names=mc["names"], sigma=mc["sigma"].tolist(),
                                    ratio_to_predicted=(mc["sigma"] / pred["sigma"]).tolist(),
                                    mean_error=mc["mean_error"].tolist())
    if out is not None:
        from .._fileio import OutputFolder, atomic_write_json, atomic_write_text

        folder = OutputFolder(out, overwrite)
        with folder as tmp:
            atomic_write_json(tmp / "plan.json", result)
            atomic_write_text(tmp / "report.md", report_markdown(result))
            write_coverage_png(plan, tmp / "coverage.png", nb)
    return result


def report_markdown(r: dict) -> str:
    """report.md of a plan.json dict."""
    cam, pred = r["camera"], r["predicted"]
    L = ["# Calibration plan", "",
         f"Camera {cam['model']} {cam['width']}x{cam['height']} px, target {r['target']['description']}, "
         f"distance {r['distance_m'][0]:g}-{r['distance_m'][1]:g} m, corner noise {r['noise_px']:g} px, "
         f"{len(r['poses'])} planned poses.", "",
         "## Predicted intrinsics (posterior sigma of the calibration adjustment at the planned poses)", "",
         "| parameter | value | predicted sigma |" + (" Monte Carlo sigma | ratio |" if "montecarlo" in r else ""),
         "|---|---|---|" + ("---|---|" if "montecarlo" in r else "")]
    for i, n in enumerate(pred["names"]):
        row = f"| {n} | {pred['values'][i]:.6g} | {pred['sigma'][i]:.3g} |"
        if "montecarlo" in r:
            mc = r["montecarlo"]
            row += f" {mc['sigma'][i]:.3g} | {mc['ratio_to_predicted'][i]:.2f} |"
        L.append(row)
    if "montecarlo" in r:
        L += ["", f"Monte Carlo: {r['montecarlo']['trials']} simulated calibrations of the same poses "
                  f"with {r['noise_px']:g} px noise."]
    corr = np.asarray(pred["correlation"])
    strong = [(pred["names"][a], pred["names"][b], corr[a, b]) for a in range(len(corr))
              for b in range(a + 1, len(corr)) if abs(corr[a, b]) > 0.9]
    L += ["", "Strong correlations (|rho| > 0.9): " + (", ".join(f"{a}/{b} {c:+.3f}" for a, b, c in strong)
                                                        if strong else "none"), ""]
    o, nb = r["objective"], r["next_best"]
    L += [f"Objective {o['name']}: {o['value']:.4g}" + (" px (RMS pixel uncertainty over the frame)"
                                                       if o["name"] == "image_rms" else ""), "",
          "## Next-best pose", "",
          f"{nb['label']}: board centre at ({nb['u_px']:.0f}, {nb['v_px']:.0f}) px, {nb['distance_m']:g} m, "
          f"tilt x {nb['tilt_x_deg']:g} deg, tilt y {nb['tilt_y_deg']:g} deg: objective "
          f"{nb['objective_before']:.4g} -> {nb['objective_after']:.4g} ({nb['reduction_pct']:.1f} % lower; "
          f"best of {nb['candidates']} candidates).", "",
          "## Board", ""]
    b = r["board_recommendation"]
    L += [f"Board long side {b['board_long_side_m']:.3f} m: {100 * b['fraction_of_image']['near']:.0f} % of "
          f"the image at the near distance, {100 * b['fraction_of_image']['far']:.0f} % at the far one "
          f"(recommended 20-60 %: long side {b['recommended_long_side_m']['min']:.3f}-"
          f"{b['recommended_long_side_m']['max']:.3f} m; suggested {b['recommended_long_side_m']['suggested']:.3f} m, "
          f"square {1000 * b['suggested_square_m']:.1f} mm).", "", f"Print: `{b['target_command']}`", ""]
    L += [f"- {n}" for n in b["notes"]]
    L += ["", "## Coverage", "",
          f"{r['coverage']['cells_covered_pct']:.0f} % of an 8x6 grid over the sensor holds corners "
          f"(coverage.png).", "", "## Poses", "", "| pose | u px | v px | distance m | tilt x | tilt y |",
          "|---|---|---|---|---|---|"]
    L += [f"| {p['label']} | {p['u_px']:.0f} | {p['v_px']:.0f} | {p['distance_m']:.3g} | {p['tilt_x_deg']:g} | "
          f"{p['tilt_y_deg']:g} |" for p in r["poses"]]
    if r["pose_notes"]:
        L += [""] + [f"- {n}" for n in r["pose_notes"]]
    return "\n".join(L) + "\n"
