"""A real block adjusted with ground control: GCPs, check points, leave-one-out, position priors.

`prepare_block(problem, control, ...)` builds once the problem every run of the block shares:
each usable control point (seen in >= 2 images, see jaxcal.block.control) becomes a tie point
with its image observations (weighted by the marker sigma) and a coordinate prior, whatever its
role; camera-position priors and an intrinsic-prior slot (zero information unless a strategy
sets one) are always present. So every role pattern (which points are GCPs and which are
checks) and every calibration strategy is the same problem structure with other data: one
compiled solver serves them all (the masks and infinite sigmas are dynamic data in jaxcal.ba).

`run_block(prep, roles, ...)` adjusts once: a check point's coordinate prior has infinite sigma,
its image observations are left out (infinite sigma) and its point is held, so it has no
influence at all; after the solve it is triangulated from the adjusted cameras and compared
with its surveyed coordinates. The start is the block moved by the similarity (Umeyama) that
takes the triangulated control GCPs (never the checks) onto their surveyed coordinates, or its
projection centres onto the position priors. `leave_one_out(prep, ...)` runs once per GCP with
that GCP as the only check point: the honest accuracy figure when there are only a handful.

Convergence: a block held by a few rough GCPs has weak modes (bending it onto its control) along
which Levenberg-Marquardt progresses slowly; with the usual relative cost tolerance 1e-6 a run
stops metres short of its minimum (Boruszyn, a left-out GCP: dZ 10.4 m at 1e-6 vs 24.4 m at the
minimum, reached from a cold and from a warm start alike at 1e-10). So block runs use
`BLOCK_FTOL` = 1e-10 and leave-one-out starts from the solution with all GCPs.

Coordinates are local (the block's `LocalFrame`: CRS coordinates minus an origin, metres); dx,
dy, dz are estimated minus surveyed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry.similarity import umeyama
from .control import match_images, triangulate_control

BLOCK_FTOL = 1e-10  # relative cost decrease at which a block run stops (module docstring)
BLOCK_MAX_STEPS = 500


def block_options(**kw):
    """SolveOptions of block runs: Cauchy loss 2 px, ftol BLOCK_FTOL, BLOCK_MAX_STEPS."""
    from .. import ba

    return ba.SolveOptions(**{"loss": "cauchy", "loss_scale_px": 2.0, "ftol": BLOCK_FTOL,
                              "max_steps": BLOCK_MAX_STEPS, **kw})


@dataclasses.dataclass
class PreparedBlock:
    """The shared problem of a block and what describes its control points.

    problem: the block (cameras, tie points, control points appended as tie points, priors).
    names, xyz (n, 3) local m, sigma (n, 3) m: the usable control points; point_index (n,):
    their index in problem.points; obs_index: per control point the indices of its observations
    in problem.obs_* ; marker_sigma_px: the sigma of their image observations. base_obs_sigma:
    problem.obs_sigma_px with every control point active. default_roles: name -> "gcp"|"check"
    from the file (and --check). num_tie_points / num_tie_obs: before the control was appended.
    """

    problem: object
    names: tuple
    xyz: np.ndarray
    sigma: np.ndarray
    point_index: np.ndarray
    obs_index: list
    marker_sigma_px: float
    base_obs_sigma: np.ndarray
    default_roles: dict
    num_tie_points: int
    num_tie_obs: int
    initial: object  # the block as read (its own frame), the start of every run


def prepare_block(problem, control=None, diagnosis=None, *, marker_sigma_px=None, check=(),
                  gcp_sigma=None, intrinsic_prior_slot=True):
    """The shared problem (module docstring). `control`: ControlPoints in the block's local
    frame with the diagnosed pixel convention applied (jaxcal.block.control.diagnose_control);
    only `diagnosis.usable` points are attached. marker_sigma_px: None = the median ray RMS of
    the GCPs (at least 1 px). check: names that are check points. gcp_sigma: (xy, z) m replacing
    the file's sigmas."""
    n_pt0, n_obs0 = problem.num_points, problem.num_observations
    obs_sigma = (np.ones(n_obs0) if problem.obs_sigma_px is None
                 else np.asarray(problem.obs_sigma_px, np.float64))
    names, xyz, sigma, pidx, oidx, roles = (), np.zeros((0, 3)), np.zeros((0, 3)), [], [], {}
    ms = 1.0
    if control is not None:
        usable = [g for g, n in enumerate(control.names) if diagnosis is None or n in diagnosis.usable]
        img = match_images(problem.image_names or (), control.obs_image_name)
        ks = [np.flatnonzero((control.obs_point == g) & (img >= 0)) for g in usable]
        X, rms, _ = triangulate_control(problem, img[np.concatenate(ks)] if ks else np.zeros(0, int),
                                        control.obs_pixels[np.concatenate(ks)] if ks else np.zeros((0, 2)),
                                        np.concatenate([np.full(len(k), j) for j, k in enumerate(ks)])
                                        if ks else np.zeros(0, int), len(usable))
        if marker_sigma_px is None:
            fin = rms[np.isfinite(rms)]
            ms = max(1.0, float(np.median(fin))) if fin.size else 1.0
        else:
            ms = float(marker_sigma_px)
        names = tuple(control.names[g] for g in usable)
        xyz = np.asarray(control.xyz, np.float64)[usable].reshape(-1, 3)
        sigma = np.asarray(control.sigma, np.float64)[usable].reshape(-1, 3)
        if gcp_sigma is not None:
            sigma = np.tile([gcp_sigma[0], gcp_sigma[0], gcp_sigma[1]], (len(usable), 1)).astype(float)
        pidx = np.arange(n_pt0, n_pt0 + len(usable))
        check = set(check)
        roles = {n: ("check" if (n in check or control.is_check[g]) else "gcp")
                 for n, g in zip(names, usable)}
        o_px, o_img, o_pt = [problem.obs_pixels], [problem.obs_image], [problem.obs_point]
        start = n_obs0
        for j, k in enumerate(ks):
            o_px.append(control.obs_pixels[k])
            o_img.append(img[k])
            o_pt.append(np.full(len(k), n_pt0 + j))
            oidx.append(np.arange(start, start + len(k)))
            start += len(k)
        extra = start - n_obs0
        obs_sigma = np.concatenate([obs_sigma, np.full(extra, ms)])
        problem = problem.replace(
            points=np.concatenate([problem.points, X.reshape(-1, 3)]),
            obs_pixels=np.concatenate(o_px), obs_image=np.concatenate(o_img).astype(np.int64),
            obs_point=np.concatenate(o_pt).astype(np.int64),
            gcp_point=pidx.astype(np.int64), gcp_xyz=xyz, gcp_sigma=sigma, gcp_names=names,
            check_xyz=None, check_obs_pixels=None, check_obs_image=None, check_obs_point=None,
            check_names=None)
    problem = problem.replace(obs_sigma_px=obs_sigma)
    if intrinsic_prior_slot and problem.intrinsic_prior_mean is None:
        k = problem.intrinsics.shape[1]
        problem = problem.replace(intrinsic_prior_mean=np.asarray(problem.intrinsics, np.float64).copy(),
                                  intrinsic_prior_cov=np.tile(np.diag(np.full(k, np.inf)),
                                                              (problem.num_cameras, 1, 1)))
    return PreparedBlock(problem=problem, names=names, xyz=xyz, sigma=sigma,
                         point_index=np.asarray(pidx, np.int64), obs_index=oidx,
                         marker_sigma_px=ms, base_obs_sigma=obs_sigma, default_roles=roles,
                         num_tie_points=n_pt0, num_tie_obs=n_obs0, initial=problem)


@dataclasses.dataclass
class BlockRun:
    """One adjustment of a prepared block: the solver's result, the control table and the
    check-point RMSE (m, NaN without checks), the datum used and notes."""

    result: object
    roles: dict
    control: list
    check_rmse_m: dict
    datum: str
    notes: list


def _datum_start(prep: PreparedBlock, problem, roles):
    """(problem moved to the datum, datum description, gauge kind)."""
    from ..io.gcp import transform_problem

    gcps = [j for j, n in enumerate(prep.names) if roles.get(n) == "gcp"]
    has_pos = (problem.position_prior_sigma is not None
               and np.sum(np.all(np.isfinite(problem.position_prior_sigma), 1)) >= 3)
    if len(gcps) >= 3:
        s, R, t = umeyama(problem.points[prep.point_index[gcps]], prep.xyz[gcps])
        moved = transform_problem(problem, s, R, t)
        return moved, f"{len(gcps)} GCPs" + (" + camera-position priors" if has_pos else ""), "controlled"
    if has_pos:
        ok = np.all(np.isfinite(problem.position_prior_sigma), 1)
        from ..ba.gauge import projection_centres

        c = projection_centres(problem.quat_wxyz, problem.translation)
        s, R, t = umeyama(c[ok], np.asarray(problem.position_prior_xyz)[ok])
        moved = transform_problem(problem, s, R, t)
        return moved, (f"camera-position priors ({int(ok.sum())} images)"
                       + (f" + {len(gcps)} GCPs" if gcps else "")), "controlled"
    return problem, "free network (no datum: fewer than 3 GCPs and no position priors)", "first_pose_and_scale"


def run_block(prep: PreparedBlock, roles=None, *, refine_intrinsics="all", options=None,
              intrinsics=None, intrinsic_prior=None, start=None, exclude_images=()):
    """Adjust the block once with `roles` (name -> "gcp" | "check"; default the file's).

    intrinsics: (n_cam, p) values to start from (default the block's); intrinsic_prior:
    (mean (n_cam, p), cov (n_cam, p, p)) or None (zero information). refine_intrinsics: names
    or "all" or () for held. start: a BundleProblem state to start from instead of the block
    moved to the datum (same structure; LM converges to the same minimum, to its tolerance).
    exclude_images: image indices left out (observations excluded, poses held; points and
    control points left without observations held): a sub-block with the same compiled solver,
    adjusted as a free network (first pose and scale of its own images). Returns BlockRun."""
    from .. import ba

    roles = dict(prep.default_roles if roles is None else roles)
    options = options or block_options()
    p = prep.initial
    sig = prep.sigma.copy()
    obs_sigma = prep.base_obs_sigma.copy()
    held = []
    for j, n in enumerate(prep.names):
        if roles.get(n) == "check":
            sig[j] = np.inf
            obs_sigma[prep.obs_index[j]] = np.inf
            held.append(int(prep.point_index[j]))
    free_net = None
    if len(exclude_images):
        ex = np.zeros(p.num_images, bool)
        ex[list(exclude_images)] = True
        obs_sigma[ex[np.asarray(p.obs_image)]] = np.inf
        active = np.isfinite(obs_sigma)
        seen = np.bincount(np.asarray(p.obs_point)[active], minlength=p.num_points) >= 2
        held = sorted(set(held) | set(np.flatnonzero(~seen).tolist()))
        sig[:] = np.inf  # a free network: the GCPs' coordinates do not enter
        keep = np.flatnonzero(~ex)
        free_net = (int(keep[0]), int(keep[len(keep) // 2]), tuple(np.flatnonzero(ex).tolist()))
    changes = dict(obs_sigma_px=obs_sigma)
    if len(prep.names):
        changes["gcp_sigma"] = sig
    if intrinsics is not None:
        changes["intrinsics"] = np.asarray(intrinsics, np.float64).reshape(p.intrinsics.shape)
    if intrinsic_prior is not None:
        changes["intrinsic_prior_mean"], changes["intrinsic_prior_cov"] = intrinsic_prior
    elif p.intrinsic_prior_mean is not None:
        k = p.intrinsics.shape[1]
        changes["intrinsic_prior_cov"] = np.tile(np.diag(np.full(k, np.inf)), (p.num_cameras, 1, 1))
    p = p.replace(**changes)
    moved, datum, gauge_kind = _datum_start(prep, p, roles)
    if start is not None:
        moved = start.replace(**changes)
    notes = []
    fixed_images = ()
    if free_net is not None:
        gauge = ba.Gauge.first_pose_and_scale(free_net[0], free_net[1])
        fixed_images = free_net[2]
        datum = f"free network of {p.num_images - len(fixed_images)} images (first pose and scale held)"
    elif gauge_kind != "controlled":
        notes.append("no datum: fewer than 3 GCPs and no camera-position priors; the block is adjusted "
                     "as a free network (first pose and scale held), the GCPs only as tie points, and "
                     "no control residual is computed (a similarity needs >= 3 points)")
        gauge = ba.Gauge.first_pose_and_scale(0, 1)
        if len(prep.names):
            moved = moved.replace(gcp_sigma=np.full_like(sig, np.inf))
    else:
        gauge = ba.Gauge.controlled()
    refine = ba.Refine(intrinsics=refine_intrinsics, fixed_points=tuple(held),
                       fixed_images=fixed_images)
    result = ba.solve(moved, refine=refine, gauge=gauge, options=options, throw=False)
    control, rmse = evaluate_control(prep, result.problem, roles)
    if gauge_kind != "controlled" and free_net is None:
        for r in control:
            r.update(dx_m=float("nan"), dy_m=float("nan"), dz_m=float("nan"), no_datum=True)
        rmse = {"x": float("nan"), "y": float("nan"), "z": float("nan")}
    return BlockRun(result=result, roles=roles, control=control, check_rmse_m=rmse, datum=datum,
                    notes=notes)


def evaluate_control(prep: PreparedBlock, adjusted, roles):
    """Control table rows {name, role, dx_m, dy_m, dz_m, reproj_px, n_images} and the check RMSE
    {x, y, z} (m). GCPs: the adjusted point minus surveyed and the RMS reprojection error of its
    observations. Checks: triangulated from the adjusted cameras, minus surveyed."""
    from ..ba.result import project_all

    rows = []
    if not len(prep.names):
        return rows, {"x": float("nan"), "y": float("nan"), "z": float("nan")}
    uv, _ = project_all(adjusted)
    err = np.linalg.norm(uv - np.asarray(adjusted.obs_pixels), axis=1)
    chk = [j for j, n in enumerate(prep.names) if roles.get(n) == "check"]
    tri = {}
    if chk:
        ks = np.concatenate([prep.obs_index[j] for j in chk])
        pt = np.concatenate([np.full(len(prep.obs_index[j]), i) for i, j in enumerate(chk)])
        X, rms, _ = triangulate_control(adjusted, np.asarray(adjusted.obs_image)[ks],
                                        np.asarray(adjusted.obs_pixels)[ks], pt, len(chk))
        tri = {j: (X[i], rms[i]) for i, j in enumerate(chk)}
    d_chk = []
    for j, n in enumerate(prep.names):
        ks = prep.obs_index[j]
        n_img = len(set(np.asarray(adjusted.obs_image)[ks].tolist()))
        if j in tri:
            X, rp = tri[j]
        else:
            X = np.asarray(adjusted.points)[prep.point_index[j]]
            rp = float(np.sqrt(np.mean(err[ks] ** 2)))
        d = X - prep.xyz[j]
        role = roles.get(n, "gcp")
        if role == "check":
            d_chk.append(d)
        rows.append(dict(name=n, role=role, dx_m=float(d[0]), dy_m=float(d[1]), dz_m=float(d[2]),
                         reproj_px=float(rp), n_images=int(n_img)))
    if d_chk:
        r = np.sqrt(np.mean(np.square(d_chk), axis=0))
        rmse = {"x": float(r[0]), "y": float(r[1]), "z": float(r[2])}
    else:
        rmse = {"x": float("nan"), "y": float("nan"), "z": float("nan")}
    return rows, rmse


def leave_one_out(prep: PreparedBlock, *, progress=None, **kw):
    """One run per GCP of the file (roles "gcp"), with that GCP the only check point; `kw` go to
    run_block (pass start= the solution with all GCPs: module docstring). Returns
    (rows: the check row of each left-out GCP, rmse {x, y, z} m over them, runs)."""
    progress = progress or (lambda msg: None)
    gcps = [n for n in prep.names if prep.default_roles.get(n) == "gcp"]
    rows, runs = [], []
    for i, n in enumerate(gcps):
        roles = dict(prep.default_roles)
        roles[n] = "check"
        run = run_block(prep, roles, **kw)
        runs.append(run)
        row = next(r for r in run.control if r["name"] == n)
        rows.append(dict(row, role="check (leave-one-out)", datum=run.datum,
                         termination=run.result.summary.termination))
        progress(f"leave-one-out {i + 1}/{len(gcps)}: {n} dx {row['dx_m']:+.3f} dy {row['dy_m']:+.3f} "
                 f"dz {row['dz_m']:+.3f} m ({run.result.summary.termination})")
    if rows:
        d = np.array([[r["dx_m"], r["dy_m"], r["dz_m"]] for r in rows])
        r = np.sqrt(np.mean(d ** 2, axis=0))
        rmse = {"x": float(r[0]), "y": float(r[1]), "z": float(r[2])}
    else:
        rmse = {"x": float("nan"), "y": float("nan"), "z": float("nan")}
    return rows, rmse, runs
