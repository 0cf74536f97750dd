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
with its surveyed coordinates. A rejected point (a blunder found by data snooping,
jaxcal.block.estimation) is left out the same way. A 2-D point ("2d": its height is not
surveyed) enters with X and Y only. The robust loss acts on the tie observations alone: the
markers are tested, not down-weighted (`BundleProblem.obs_robust`). Group sigmas are scaled
per run by `sigma_factors` (the variance components) and single marker observations left out
by `excluded_obs`, all as data of the same compiled solver. The start is the block moved by the similarity (Umeyama) that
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
# sigma (m) of the pseudo-observations that make the best-fitting plane of 2-D control the
# vertical datum: loose enough that they only fix the block's height and tilt (a minimal
# datum), not its shape
PLANE_DATUM_SIGMA_M = 1000.0
FACTOR_GROUPS = ("tie", "marker", "gcp_xy", "gcp_z", "position_xy", "position_z",
                 "intrinsic_prior")
ROLES = ("gcp", "2d", "check", "rejected")


# The tie points' robust loss: Huber at 3 sigma keeps Gaussian residuals at their full weight
# (a redescending loss such as Cauchy down-weights every residual, which under-weights the tie
# group against the others and biases their variance components) and bounds the gross ones.
BLOCK_LOSS = ("huber", 3.0)


def block_options(**kw):
    """SolveOptions of block runs: the tie points' BLOCK_LOSS (scale in sigmas), ftol
    BLOCK_FTOL, BLOCK_MAX_STEPS; `kw` (None values ignored) override them."""
    from .. import ba

    kw = {k: v for k, v in kw.items() if v is not None}
    return ba.SolveOptions(**{"loss": BLOCK_LOSS[0], "loss_scale_px": BLOCK_LOSS[1],
                              "ftol": BLOCK_FTOL, "max_steps": BLOCK_MAX_STEPS, **kw})


@dataclasses.dataclass
class PreparedBlock:
    """The shared problem of a block and what describes its control points.

    problem: the block (cameras, tie points, control points appended as tie points, priors).
    names, xyz (n, 3) local m, sigma (n, 3) m: the usable control points; point_index (n,):
    their index in problem.points; obs_index: per control point the indices of its observations
    in problem.obs_* ; marker_sigma_px: the sigma of their image observations. base_obs_sigma:
    problem.obs_sigma_px with every control point active. default_roles: name -> "gcp", "2d"
    (a GCP without a surveyed height) or "check", from the file (and --check). is_2d (n,):
    points whose heights are not surveyed. num_tie_points / num_tie_obs: before the control
    was appended.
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
    is_2d: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, bool))

    @property
    def marker_obs(self) -> np.ndarray:
        """Indices of every control point's image observations in problem.obs_*."""
        return (np.concatenate(self.obs_index).astype(np.int64) if self.obs_index
                else np.zeros(0, np.int64))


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
        is_2d = np.asarray(control.is_2d, bool)[usable].reshape(-1)
        roles = {n: ("check" if (n in check or control.is_check[g]) else
                     "2d" if is_2d[j] else "gcp")
                 for j, (n, g) in enumerate(zip(names, usable))}
        sigma[is_2d, 2] = np.inf  # no surveyed height, whatever --gcp-sigma says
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
        robust = np.concatenate([np.ones(n_obs0, bool), np.zeros(extra, bool)])
        problem = problem.replace(
            obs_robust=robust,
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
                         num_tie_points=n_pt0, num_tie_obs=n_obs0, initial=problem,
                         is_2d=(is_2d if control is not None else np.zeros(0, bool)))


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
    plane_datum: bool = False  # the 2-D control's best-fitting plane holds the vertical


def _datum_start(prep: PreparedBlock, problem, roles):
    """(problem moved to the datum, datum description, gauge kind). 3-D GCPs (>= 3) hold the
    datum; else camera positions; else >= 3 GCPs of which some are 2-D hold it with the
    best-fitting plane through them as the vertical ("plane")."""
    from ..io.gcp import transform_problem

    gcps = [j for j, n in enumerate(prep.names) if roles.get(n) == "gcp"]
    flat = [j for j, n in enumerate(prep.names) if roles.get(n) == "2d"]
    has_pos = (problem.position_prior_sigma is not None
               and np.sum(np.all(np.isfinite(problem.position_prior_sigma), 1)) >= 3)
    both = " + ".join(([f"{len(gcps)} GCPs"] if gcps or not flat else [])
                      + ([f"{len(flat)} 2-D GCPs (X, Y)"] if flat else []))
    if len(gcps) >= 3:
        s, R, t = umeyama(problem.points[prep.point_index[gcps]], prep.xyz[gcps])
        moved = transform_problem(problem, s, R, t)
        return moved, both + (" + camera-position priors" if has_pos else ""), "controlled"
    if flat and has_pos:
        ok = np.all(np.isfinite(problem.position_prior_sigma), 1)
        from ..ba.gauge import projection_centres

        c = projection_centres(problem.quat_wxyz, problem.translation)
        s, R, t = umeyama(c[ok], np.asarray(problem.position_prior_xyz)[ok])
        moved = transform_problem(problem, s, R, t)
        return moved, (f"{both}; vertical from the camera positions ({int(ok.sum())} "
                       f"images)"), "controlled"
    if len(gcps) + len(flat) >= 3 and flat:
        use = gcps + flat
        s, R, t = umeyama(problem.points[prep.point_index[use]], prep.xyz[use])
        moved = transform_problem(problem, s, R, t)
        h = float(np.mean(prep.xyz[flat, 2]))
        return moved, (f"{both}; vertical: the best-fitting plane through the control at its "
                       f"mean height {h:.3f} m (no surveyed heights and no camera positions: "
                       f"the smallest vertical datum that holds the block)"), "plane"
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
              intrinsics=None, intrinsic_prior=None, start=None, exclude_images=(),
              sigma_factors=None, excluded_obs=()):
    """Adjust the block once with `roles` (name -> "gcp" | "check"; default the file's).

    intrinsics: (n_cam, p) values to start from (default the block's); intrinsic_prior:
    (mean (n_cam, p), cov (n_cam, p, p)) or None (zero information). refine_intrinsics: names
    or "all" or () for held. start: a BundleProblem state to start from instead of the block
    moved to the datum (same structure; LM converges to the same minimum, to its tolerance).
    exclude_images: image indices left out (observations excluded, poses held; points and
    control points left without observations held): a sub-block with the same compiled solver,
    adjusted as a free network (first pose and scale of its own images). sigma_factors:
    {group: factor} scaling the a-priori sigmas of FACTOR_GROUPS (default 1); excluded_obs:
    marker observation indices left out (rejected blunders). Returns BlockRun."""
    from .. import ba

    roles = dict(prep.default_roles if roles is None else roles)
    bad = sorted({r for r in roles.values()} - set(ROLES))
    if bad:
        raise ValueError(f"run_block(roles=...): unknown role(s) {bad}; use one of {ROLES}")
    options = options or block_options()
    fac = {g: 1.0 for g in FACTOR_GROUPS}
    fac.update(sigma_factors or {})
    p = prep.initial
    sig = prep.sigma.copy()
    sig[:, :2] *= fac["gcp_xy"]
    sig[:, 2] *= fac["gcp_z"]
    obs_sigma = prep.base_obs_sigma.copy()
    obs_sigma[:prep.num_tie_obs] *= fac["tie"]
    obs_sigma[prep.num_tie_obs:] *= fac["marker"]
    if len(excluded_obs):
        obs_sigma[np.asarray(list(excluded_obs), np.int64)] = np.inf
    held = []
    for j, n in enumerate(prep.names):
        if roles.get(n) in ("check", "rejected"):
            sig[j] = np.inf
            obs_sigma[prep.obs_index[j]] = np.inf
            held.append(int(prep.point_index[j]))
        elif roles.get(n) == "2d":
            sig[j, 2] = np.inf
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
    if p.position_prior_sigma is not None:
        changes["position_prior_sigma"] = (np.asarray(p.position_prior_sigma, np.float64)
                                           * np.array([fac["position_xy"], fac["position_xy"],
                                                       fac["position_z"]]))
    if len(prep.names):
        changes["gcp_sigma"] = sig
    if intrinsics is not None:
        changes["intrinsics"] = np.asarray(intrinsics, np.float64).reshape(p.intrinsics.shape)
    if intrinsic_prior is not None:
        changes["intrinsic_prior_mean"], changes["intrinsic_prior_cov"] = intrinsic_prior
    elif p.intrinsic_prior_mean is not None:
        k = p.intrinsics.shape[1]
        changes["intrinsic_prior_cov"] = np.tile(np.diag(np.full(k, np.inf)), (p.num_cameras, 1, 1))
    if "intrinsic_prior_cov" in changes and fac["intrinsic_prior"] != 1.0:
        changes["intrinsic_prior_cov"] = (np.asarray(changes["intrinsic_prior_cov"], np.float64)
                                          * fac["intrinsic_prior"] ** 2)
    p = p.replace(**changes)
    moved, datum, gauge_kind = _datum_start(prep, p, roles)
    plane = gauge_kind == "plane"
    if plane:  # the 2-D points' heights become the loose plane pseudo-observations
        for j, n in enumerate(prep.names):
            if roles.get(n) == "2d":
                sig[j, 2] = PLANE_DATUM_SIGMA_M
        changes["gcp_sigma"] = sig
        p = p.replace(gcp_sigma=sig)
        moved = moved.replace(gcp_sigma=sig)
        gauge_kind = "controlled"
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
    control, rmse = evaluate_control(prep, result.problem, roles, excluded_obs)
    if gauge_kind != "controlled" and free_net is None:
        for r in control:
            r.update(dx_m=float("nan"), dy_m=float("nan"), dz_m=float("nan"), no_datum=True)
        rmse = {"x": float("nan"), "y": float("nan"), "z": float("nan")}
    return BlockRun(result=result, roles=roles, control=control, check_rmse_m=rmse, datum=datum,
                    notes=notes, plane_datum=plane)


def evaluate_control(prep: PreparedBlock, adjusted, roles, excluded_obs=()):
    """Control table rows {name, role, dx_m, dy_m, dz_m, reproj_px, n_images} and the check RMSE
    {x, y, z} (m). GCPs: the adjusted point minus surveyed and the RMS reprojection error of its
    observations in the adjustment. Checks and rejected points: triangulated from the adjusted
    cameras with their observations that are not excluded, minus surveyed (a rejected point
    never enters the RMSE). No height difference (NaN) for a point without a surveyed height;
    the check RMSE's Z is NaN when no check point has one."""
    from ..ba.result import project_all

    rows = []
    nan = float("nan")
    if not len(prep.names):
        return rows, {"x": nan, "y": nan, "z": nan}
    uv, _ = project_all(adjusted)
    err = np.linalg.norm(uv - np.asarray(adjusted.obs_pixels), axis=1)
    excluded = np.zeros(adjusted.num_observations, bool)
    if len(excluded_obs):
        excluded[np.asarray(list(excluded_obs), np.int64)] = True
    kept = [prep.obs_index[j][~excluded[prep.obs_index[j]]] for j in range(len(prep.names))]
    tri_pts = [j for j, n in enumerate(prep.names) if roles.get(n) in ("check", "rejected")
               and len(kept[j])]
    tri = {}
    if tri_pts:
        ks = np.concatenate([kept[j] for j in tri_pts])
        pt = np.concatenate([np.full(len(kept[j]), i) for i, j in enumerate(tri_pts)])
        X, rms, _ = triangulate_control(adjusted, np.asarray(adjusted.obs_image)[ks],
                                        np.asarray(adjusted.obs_pixels)[ks], pt, len(tri_pts))
        tri = {j: (X[i], rms[i]) for i, j in enumerate(tri_pts)}
    d_chk = []
    for j, n in enumerate(prep.names):
        ks = kept[j]
        n_img = len(set(np.asarray(adjusted.obs_image)[ks].tolist()))
        role = roles.get(n, "gcp")
        if role in ("check", "rejected"):
            X, rp = tri.get(j, (np.full(3, np.nan), nan))
        else:
            X = np.asarray(adjusted.points)[prep.point_index[j]]
            rp = float(np.sqrt(np.mean(err[ks] ** 2))) if len(ks) else nan
        d = X - prep.xyz[j]
        if len(prep.is_2d) and prep.is_2d[j]:
            d = np.array([d[0], d[1], np.nan])
        if role == "check":
            d_chk.append(d)
        rows.append(dict(name=n, role=role, dx_m=float(d[0]), dy_m=float(d[1]), dz_m=float(d[2]),
                         reproj_px=float(rp), n_images=int(n_img)))
    if d_chk:
        dc = np.asarray(d_chk, np.float64)
        r = [float(np.sqrt(np.nanmean(dc[:, a] ** 2))) if np.any(np.isfinite(dc[:, a]))
             else nan for a in range(3)]
        rmse = {"x": r[0], "y": r[1], "z": r[2]}
    else:
        rmse = {"x": nan, "y": nan, "z": nan}
    return rows, rmse


def leave_one_out(prep: PreparedBlock, *, progress=None, roles=None, **kw):
    """One run per GCP (roles "gcp" or "2d"; default the file's roles, else `roles`, e.g. with
    the rejected points of an estimated run), with that GCP the only check point; `kw` go to
    run_block (pass start= the solution with all GCPs, and that run's sigma_factors and
    excluded_obs: module docstring). Returns (rows: the check row of each left-out GCP, rmse
    {x, y, z} m over them, runs)."""
    progress = progress or (lambda msg: None)
    base = dict(prep.default_roles if roles is None else roles)
    gcps = [n for n in prep.names if base.get(n) in ("gcp", "2d")]
    rows, runs = [], []
    for i, n in enumerate(gcps):
        roles = dict(base)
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
        r = [float(np.sqrt(np.nanmean(d[:, a] ** 2))) if np.any(np.isfinite(d[:, a]))
             else float("nan") for a in range(3)]
        rmse = {"x": r[0], "y": r[1], "z": r[2]}
    else:
        rmse = {"x": float("nan"), "y": float("nan"), "z": float("nan")}
    return rows, rmse, runs
