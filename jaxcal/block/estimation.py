"""A block adjusted the geodesists' way: variance components, then data snooping on the control.

`adjust_estimated(prep, ...)` runs the block (jaxcal.block.adjust.run_block) and then

1. estimates the a-posteriori sigma of each observation group (tie observations, markers, GCP
   coordinates XY and Z, camera positions XY and Z, intrinsic priors) by Foerstner's
   variance-component estimator with the groups' redundancy numbers
   (jaxcal.block.statistics), re-solving with the new weights until the components settle.
   A group whose redundancy is below statistics.MIN_REDUNDANCY keeps its a-priori sigma, and
   `accuracy="file"` keeps the control file's (or --gcp-sigma's) GCP sigmas;
2. tests every marker observation and every GCP coordinate by Baarda's data snooping: the
   largest normalised residual beyond the critical value (significance `alpha`) is rejected,
   one at a time, and the block re-solved (from the last solution, with the same compiled
   solver) and re-estimated. A rejected marker observation leaves the adjustment; a rejected
   coordinate, or a point whose every marker observation was rejected, makes the point
   "rejected": it never counts as a GCP again.

The robust loss stays on the tie observations only (run_block: the markers are outside it),
so a blunder in the control is found and named instead of silently down-weighted. The a-priori
GCP sigma of an estimated run starts from how well the GCPs' rays fit their coordinates by a
similarity, so the first solve already weights them realistically.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .adjust import block_options, run_block
from .statistics import (GROUP_TEXT, MIN_REDUNDANCY, block_statistics, critical_value,
                         critical_value_2d, normalised_markers, normalised_residuals)

ACCURACY = ("estimate", "file")
VCE_TOLERANCE = 0.02  # relative change of every sigma at which the components have settled
MAX_VCE_ITERATIONS = 10
# The smallest sigma a group may be estimated at: an error-free group (simulated control)
# would otherwise drive its estimate, and with it its weight, towards zero over the iterations.
SIGMA_FLOOR = {"tie": 0.02, "marker": 0.02, "gcp_xy": 1e-3, "gcp_z": 1e-3, "position_xy": 1e-3,
               "position_z": 1e-3, "intrinsic_prior": 0.01}


@dataclasses.dataclass
class VarianceComponent:
    """One observation group: a-priori and estimated sigma (the group's unit: px or m, or prior
    sigmas for intrinsic priors), its redundancy and rows, and whether it was estimated
    (determined: redundancy >= MIN_REDUNDANCY and the group not held)."""

    group: str
    sigma_prior: float
    sigma_estimated: float
    redundancy: float
    determined: bool
    rows: int
    note: str | None = None

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Rejection:
    """A blunder removed by data snooping. kind: "marker" (one image observation) or "gcp"
    (a surveyed coordinate); w: its normalised residual and critical value; residual_px
    (markers) or residual_m (coordinates); reason: the sentence for the report."""

    kind: str
    point: str
    image: str | None
    axis: str | None
    w: float
    critical: float
    residual_px: float | None
    residual_m: float | None
    reason: str

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class EstimatedRun:
    """The final run and how it was reached: sigma_factors (group -> factor on the a-priori
    sigmas), components, rejections (in order), excluded_obs (marker observation indices),
    per-point test results (name -> dict(w, redundancy, rows)), marker rows (one dict per
    marker observation), the LM steps of each solve, notes."""

    run: object
    sigma_factors: dict
    components: list
    rejections: list
    excluded_obs: tuple
    point_tests: dict
    markers: list
    steps: list
    alpha: float
    snooping: bool
    accuracy: str
    notes: list
    critical: dict = dataclasses.field(default_factory=dict)  # group -> critical |w|


def _a_priori(prep, p0) -> dict:
    """The groups' a-priori sigmas (medians of their rows)."""
    out = {"tie": float(np.median(prep.base_obs_sigma[:prep.num_tie_obs])),
           "marker": float(prep.marker_sigma_px)}
    if len(prep.names):
        out["gcp_xy"] = float(np.median(prep.sigma[:, :2]))
        z = prep.sigma[~prep.is_2d, 2] if len(prep.is_2d) else prep.sigma[:, 2]
        out["gcp_z"] = float(np.median(z)) if z.size else float("nan")
    if p0.position_prior_sigma is not None:
        ps = np.asarray(p0.position_prior_sigma, np.float64)
        ok = np.all(np.isfinite(ps), axis=1)
        if ok.any():
            out["position_xy"] = float(np.median(ps[ok, :2]))
            out["position_z"] = float(np.median(ps[ok, 2]))
    out["intrinsic_prior"] = 1.0
    return out


def initial_gcp_factors(prep, roles) -> dict:
    """Factors on the GCP sigmas from how well the GCPs' rays (triangulated from the block as
    read) fit their coordinates by a similarity: the per-axis RMS of that fit over the
    a-priori sigma, where it is larger (>= 4 3-D GCPs; otherwise none)."""
    from ..geometry.similarity import umeyama

    use = [j for j, n in enumerate(prep.names) if roles.get(n) == "gcp"]
    if len(use) < 4:
        return {}
    X = np.asarray(prep.initial.points)[prep.point_index[use]]
    s, R, t = umeyama(X, prep.xyz[use])
    d = s * X @ R.T + t - prep.xyz[use]
    # the fit's redundancy is 3n - 7 of 3n coordinates
    scale = np.sqrt(3 * len(use) / max(3 * len(use) - 7, 1))
    rms_xy = float(np.sqrt(np.mean(d[:, :2] ** 2))) * scale
    rms_z = float(np.sqrt(np.mean(d[:, 2] ** 2))) * scale
    sxy = float(np.median(prep.sigma[use, :2]))
    sz = float(np.median(prep.sigma[use, 2]))
    return {"gcp_xy": max(1.0, rms_xy / sxy), "gcp_z": max(1.0, rms_z / sz)}


def _components(stats, prep, roles) -> dict:
    """{group: (omega, redundancy, rows)} with rows that are no group's (2-D points' plane
    pseudo-observations) left out."""
    g = stats.groups.get("gcp")
    if g is not None:
        r = g.r.copy()
        for j, n in enumerate(prep.names):
            if roles.get(n) == "2d":
                r[j, 2] = np.nan
        stats.groups["gcp"] = dataclasses.replace(g, r=r)
    return stats.components()


def _estimated(group, accuracy) -> bool:
    return not (accuracy == "file" and group in ("gcp_xy", "gcp_z"))


def _marker_obs(prep, roles, excluded):
    keep = []
    for j, n in enumerate(prep.names):
        if roles.get(n) in ("gcp", "2d"):
            keep.extend(int(o) for o in prep.obs_index[j] if int(o) not in excluded)
    return np.asarray(sorted(keep), np.int64)


def adjust_estimated(prep, roles=None, *, accuracy: str = "estimate", snooping: bool = True,
                     alpha: float = 0.001, options=None, start=None, progress=None,
                     max_rejections: int | None = None, **run_kw) -> EstimatedRun:
    """Adjust `prep` with variance-component estimation and data snooping (module docstring).
    accuracy: "estimate" or "file" (GCP sigmas held); alpha: significance of each test;
    run_kw: run_block's refine_intrinsics, intrinsics, intrinsic_prior. Returns EstimatedRun."""
    if accuracy not in ACCURACY:
        raise ValueError(f"accuracy={accuracy!r} must be one of {ACCURACY}")
    if not (0.0 < alpha < 0.5):
        raise ValueError(f"--snooping-alpha must be in (0, 0.5), got {alpha}")
    progress = progress or (lambda msg: None)
    options = options or block_options()
    roles = dict(prep.default_roles if roles is None else roles)
    factors = initial_gcp_factors(prep, roles) if accuracy == "estimate" else {}
    start_factors = dict(factors)
    undetermined: set[str] = set()  # too weak to estimate: keeps its start sigma
    low: dict[str, int] = {}  # passes in a row with a group's redundancy below the minimum
    prior = _a_priori(prep, prep.initial)
    excluded: set[int] = set()
    rejections: list[Rejection] = []
    steps = []
    notes = []
    n_marker = sum(len(k) for k in prep.obs_index)
    max_rejections = (max(1, n_marker // 2) if max_rejections is None else max_rejections)

    def solve(start_state):
        run = run_block(prep, roles, options=options, start=start_state, sigma_factors=factors,
                        excluded_obs=tuple(sorted(excluded)), **run_kw)
        steps.append(int(run.result.summary.iterations))
        return run

    run = solve(start)
    if run.result.covariance is None:
        why = run.result.summary.covariance_warning or "it was not computed"
        notes.append(f"no posterior covariance ({why}): variance components and data "
                     "snooping were skipped; the a-priori sigmas were used")
        return EstimatedRun(run, factors, [], [], (), {}, [], steps, alpha, snooping, accuracy,
                            notes)
    vce_it = 0
    held_back = False  # a rejection that would cost the datum ends the snooping
    while True:
        stats = block_statistics(run.result, prep, _marker_obs(prep, roles, excluded),
                                 options.loss, options.loss_scale_px)
        comps = _components(stats, prep, roles)
        # a group whose redundancy is below MIN_REDUNDANCY at the start weights, or falls
        # below it in two passes running (two groups that only their sum determines, like a
        # few GCPs' markers and coordinates, trade their variance until one collapses; a
        # single dip is an iteration overshooting), goes back to its start sigma and is not
        # estimated again: no oscillation, no collapse
        for g, (_, red, rows) in comps.items():
            if not rows or not _estimated(g, accuracy):
                continue
            low[g] = low.get(g, 0) + 1 if red < MIN_REDUNDANCY else 0
            if low[g] >= 2 or (low[g] and vce_it == 0 and not rejections):
                undetermined.add(g)
        # the worst blunder first (after one update of the components, so that a group's
        # sigma is not judged at an a-priori value far from the data): one at a time
        if (snooping and not held_back and len(rejections) < max_rejections
                and (vce_it > 0 or accuracy == "file")):
            cand = _worst(stats, comps, prep, roles, accuracy, alpha, run)
            if cand is not None:
                rej, obs_idx = cand
                if not _keeps_datum(prep, roles, rej, run):
                    notes.append(f"{rej.point}: {rej.reason}; not rejected, because without it "
                                 f"the block would have no datum")
                    held_back = True
                else:
                    rejections.append(rej)
                    progress(f"data snooping: rejected {rej.reason}")
                    if rej.kind == "marker":
                        excluded.add(int(obs_idx))
                        j = prep.names.index(rej.point)
                        if all(int(o) in excluded for o in prep.obs_index[j]):
                            roles[rej.point] = "rejected"
                    else:
                        roles[rej.point] = "rejected"
                    run = solve(_realigned(prep, roles, run.result.problem))
                    continue
        change = 0.0
        new = dict(factors)
        for g, (om, red, rows) in comps.items():
            if rows == 0 or not _estimated(g, accuracy):
                continue
            if g in undetermined:
                target = start_factors.get(g, 1.0)
            else:
                floor = SIGMA_FLOOR.get(g, 0.0) / max(prior.get(g, 1.0), 1e-300)
                target = max(factors.get(g, 1.0) * float(np.sqrt(max(om, 0.0) / red)), floor)
            change = max(change, abs(target / factors.get(g, 1.0) - 1.0))
            new[g] = target
        if change < VCE_TOLERANCE or vce_it >= MAX_VCE_ITERATIONS:
            if change >= VCE_TOLERANCE:
                notes.append(f"the variance components had not settled after "
                             f"{MAX_VCE_ITERATIONS} iterations (last change {100 * change:.0f} %)")
            break
        factors = new
        vce_it += 1
        run = solve(run.result.problem)
        progress(f"variance components, iteration {vce_it}: "
                 + ", ".join(f"{g} {prior.get(g, 1.0) * factors.get(g, 1.0):.3g}"
                             for g in comps if comps[g][2]))
    if len(rejections) >= max_rejections and snooping:
        notes.append(f"data snooping stopped after {len(rejections)} rejections (the limit, half "
                     f"the marker observations): the control is unreliable throughout")
    _rescale_covariance(run.result, comps)
    components = _component_table(comps, factors, prior, accuracy, undetermined, start_factors)
    point_tests, markers = _point_tests(stats, comps, prep, roles, accuracy, excluded, run, alpha)
    critical = {name: k for name, _, k, _ in _tests(stats, comps, accuracy, alpha)}
    return EstimatedRun(run=run, sigma_factors=factors, components=components,
                        rejections=rejections, excluded_obs=tuple(sorted(excluded)),
                        point_tests=point_tests, markers=markers, steps=steps, alpha=alpha,
                        snooping=snooping, accuracy=accuracy, notes=notes, critical=critical)


def _rescale_covariance(result, comps) -> None:
    """The variance factor of the final run's covariance from the groups' square sums (the tie
    group's robust one over the loss's consistency factor, so it is unbiased for Gaussian
    residuals) instead of the solver's robust cost, which under-counts the ties and makes every
    sigma too small and every t too large. With the components settled it is close to 1. The
    intrinsic report's sigmas and t values follow; correlations do not change."""
    om = sum(c[0] for c in comps.values() if c[2])
    red = sum(c[1] for c in comps.values() if c[2])
    if result.covariance is None or red <= 0:
        return
    s2 = om / red
    old = float(result.covariance.sigma0_sq)
    if not (np.isfinite(s2) and s2 > 0 and old > 0):
        return
    k = float(np.sqrt(s2 / old))
    result.covariance.sigma0_sq = s2
    result.summary.sigma0 = float(np.sqrt(s2))
    for g in result.intrinsics_report or []:
        g.sigma = np.asarray(g.sigma, np.float64) * k
        g.t_stat = np.asarray(g.t_stat, np.float64) / k
        g.warnings = ([w for w in g.warnings if " insignificant: |t| = " not in w]
                      + [f"{n} insignificant: |t| = {abs(t):.2f} < 2"
                         for n, t in zip(g.names, g.t_stat) if abs(t) < 2.0])


def _tests(stats, comps, accuracy, alpha):
    """[(group, w (n, c), critical value, RowGroup)] for the marker group (one 2-D test per
    observation: c = 1) and the GCP-coordinate groups (one test per axis: c = 3, NaN on the
    other group's axes)."""
    out = []
    g = stats.groups.get("marker")
    if g is not None and "marker" in comps and len(g.owner):
        om, red, _ = comps["marker"]
        w, dof = normalised_markers(g, om, red, red >= MIN_REDUNDANCY)
        out.append(("marker", w[:, None], critical_value_2d(alpha, dof), g))
    g = stats.groups.get("gcp")
    if g is not None:
        for name, cols in (("gcp_xy", [0, 1]), ("gcp_z", [2])):
            if name not in comps or comps[name][2] == 0:
                continue
            om, red, _ = comps[name]
            est = red >= MIN_REDUNDANCY and _estimated(name, accuracy)
            w, dof = normalised_residuals(g.e[:, cols], g.r[:, cols], om, red, est)
            full = np.full(g.e.shape, np.nan)
            full[:, cols] = w
            out.append((name, full, critical_value(alpha, dof), g))
    return out


def _worst(stats, comps, prep, roles, accuracy, alpha, run):
    """(Rejection, marker observation index or None) of the test furthest beyond its
    critical value, or None when every test passes."""
    best = None
    p = run.result.problem
    for name, w, k, g in _tests(stats, comps, accuracy, alpha):
        a = np.where(np.isfinite(w), np.abs(w), 0.0)
        if not a.size or a.max() <= k:
            continue
        i, c = np.unravel_index(int(np.argmax(a)), a.shape)
        ratio = a[i, c] / k
        if best is not None and ratio <= best[0]:
            continue
        if name == "marker":
            o = int(g.owner[i])
            j = int(np.flatnonzero([o in set(ix.tolist()) for ix in prep.obs_index])[0])
            sig = float(np.asarray(p.obs_sigma_px)[o])
            v = g.e[i] * sig
            img = (p.image_names[int(p.obs_image[o])] if p.image_names else str(int(p.obs_image[o])))
            rej = Rejection("marker", prep.names[j], img, None, float(w[i, c]), k,
                            float(np.hypot(*v)), None,
                            f"marker of {prep.names[j]} in {img}: w = {a[i, c]:.1f} > {k:.2f} "
                            f"(alpha {alpha:g}), adjustment residual {np.hypot(*v):.1f} px: a mis-clicked "
                            f"or mislabelled target")
            best = (ratio, rej, o)
        else:
            j = int(g.owner[i])
            gs = np.asarray(p.gcp_sigma, np.float64)[j, c]
            v = float(g.e[i, c] * gs)
            ax = "XYZ"[c]
            rej = Rejection("gcp", prep.names[j], None, ax, float(w[i, c]), k, None, v,
                            f"{ax} coordinate of {prep.names[j]}: |w| = {a[i, c]:.1f} > {k:.2f} "
                            f"(alpha {alpha:g}), adjustment residual {v:+.3f} m: the surveyed coordinate "
                            f"disagrees with the point's rays (a wrong coordinate or a "
                            f"mislabelled target)")
            best = (ratio, rej, None)
    return None if best is None else (best[1], best[2])


def _realigned(prep, roles, problem):
    """`problem` moved by the similarity that takes its remaining 3-D GCPs onto their surveyed
    coordinates: a rejected coordinate shifts the datum rigidly, a move Levenberg-Marquardt
    makes only slowly (the whole block at once, damped), so the re-solve starts after it.
    Unchanged with fewer than 3 such GCPs or with camera positions (they hold the datum too)."""
    from ..geometry.similarity import umeyama
    from ..io.gcp import transform_problem

    if problem.position_prior_sigma is not None and np.any(
            np.all(np.isfinite(np.asarray(problem.position_prior_sigma)), 1)):
        return problem
    use = [j for j, n in enumerate(prep.names) if roles.get(n) == "gcp"]
    if len(use) < 3:
        return problem
    s, R, t = umeyama(np.asarray(problem.points)[prep.point_index[use]], prep.xyz[use])
    return transform_problem(problem, s, R, t)


def _keeps_datum(prep, roles, rej, run) -> bool:
    """Whether the block keeps a datum after the rejection (>= 3 GCPs, or camera positions)."""
    p = run.result.problem
    if p.position_prior_sigma is not None and np.sum(
            np.all(np.isfinite(np.asarray(p.position_prior_sigma)), 1)) >= 3:
        return True
    if rej.kind == "marker":
        j = prep.names.index(rej.point)
        return True if len(prep.obs_index[j]) > 1 else _count(prep, roles, rej.point) >= 3
    return _count(prep, roles, rej.point) >= 3


def _count(prep, roles, without):
    return sum(1 for n in prep.names if roles.get(n) in ("gcp", "2d") and n != without)


def _component_table(comps, factors, prior, accuracy, undetermined, start_factors) -> list:
    """One VarianceComponent per group with rows; sigma_estimated is the sigma the final run
    used (for a group not estimated: its a-priori sigma, or the start value from the GCPs'
    similarity fit, said so)."""
    out = []
    for g, (om, red, rows) in comps.items():
        if rows == 0:
            continue
        s0 = prior.get(g, 1.0)
        held = not _estimated(g, accuracy)
        det = not held and g not in undetermined
        f0 = start_factors.get(g, 1.0)
        used = s0 * factors.get(g, 1.0)
        if held:
            note = "held at the file's sigma (--gcp-accuracy file)"
        elif det:
            floor = SIGMA_FLOOR.get(g, 0.0)
            note = (f"at its floor {floor:g}: the group fits better than that, to its precision"
                    if used <= floor * (1 + 1e-9) else None)
        elif f0 != 1.0:
            note = (f"redundancy below {MIN_REDUNDANCY:g}: not determined; kept at {used:.3g}, "
                    f"how well the GCPs' rays fit their coordinates by a similarity")
        else:
            note = (f"redundancy below {MIN_REDUNDANCY:g}: not determined; the a-priori sigma "
                    f"is kept")
        out.append(VarianceComponent(group=g, sigma_prior=s0, sigma_estimated=used,
                                     redundancy=red, determined=det, rows=rows, note=note))
    return out


def _point_tests(stats, comps, prep, roles, accuracy, excluded, run, alpha):
    """Per control point: the largest |w| of its tests, the largest |w| over its test's critical
    value, its rows' redundancy; and one row per marker observation (image, residual px, w,
    redundancy, status)."""
    p = run.result.problem
    per = {n: {"w": None, "w_over_critical": None, "redundancy": 0.0, "rows": 0}
           for n in prep.names}
    tests = _tests(stats, comps, accuracy, alpha)
    where = {}
    for j, ix in enumerate(prep.obs_index):
        for o in ix:
            where[int(o)] = j
    markers = []
    for name, w, k, g in tests:
        for i in range(len(g.owner)):
            j = where[int(g.owner[i])] if name == "marker" else int(g.owner[i])
            cols = [0, 1] if name in ("marker", "gcp_xy") else [2]
            wi = w[i] if name == "marker" else w[i, cols]
            ri = g.r[i, cols]
            if not np.any(np.isfinite(ri)):
                continue
            d = per[prep.names[j]]
            d["redundancy"] += float(np.nansum(ri))
            d["rows"] += int(np.isfinite(ri).sum())
            if np.any(np.isfinite(wi)):
                m = float(np.nanmax(np.abs(wi)))
                d["w"] = m if d["w"] is None else max(d["w"], m)
                q = m / k
                d["w_over_critical"] = q if d["w_over_critical"] is None else max(
                    d["w_over_critical"], q)
    # marker rows, rejected ones included; a held point (check, rejected) is first
    # triangulated from its kept observations, as the control table does
    from ..ba.result import project_all
    from .control import triangulate_control

    X = np.array(p.points, np.float64, copy=True)
    for j, n in enumerate(prep.names):
        if roles.get(n) in ("check", "rejected"):
            ks = np.asarray([o for o in prep.obs_index[j] if int(o) not in excluded], np.int64)
            if len(ks) >= 2:
                Xj, _, _ = triangulate_control(p, np.asarray(p.obs_image)[ks],
                                               np.asarray(p.obs_pixels)[ks],
                                               np.zeros(len(ks), np.int64), 1)
                X[prep.point_index[j]] = Xj[0]
    uv, _ = project_all(p.replace(points=X))
    mg = stats.groups.get("marker")
    mw = {}
    if mg is not None:
        wm = next((t[1] for t in tests if t[0] == "marker"), None)
        for i, o in enumerate(mg.owner):
            ok = wm is not None and np.isfinite(wm[i, 0])
            mw[int(o)] = (float(wm[i, 0]) if ok else None, float(np.nansum(mg.r[i])))
    for j, ix in enumerate(prep.obs_index):
        for o in ix:
            o = int(o)
            d = uv[o] - np.asarray(p.obs_pixels)[o]
            img = p.image_names[int(p.obs_image[o])] if p.image_names else str(int(p.obs_image[o]))
            w, r = mw.get(o, (None, None))
            status = ("rejected" if o in excluded else
                      roles.get(prep.names[j], "gcp"))
            markers.append(dict(point=prep.names[j], image=img, du_px=float(d[0]),
                                dv_px=float(d[1]), residual_px=float(np.hypot(*d)), w=w,
                                redundancy=r, status=status))
    return per, markers


def describe(est: EstimatedRun) -> list:
    """Report sentences on the estimated accuracies, each computed from the table beside it."""
    out = []
    for c in est.components:
        unit = "px" if c.group in ("tie", "marker") else "" if c.group == "intrinsic_prior" else "m"
        text = GROUP_TEXT.get(c.group, c.group)
        if c.determined:
            ratio = c.sigma_estimated / c.sigma_prior if c.sigma_prior else float("nan")
            out.append(f"{text}: estimated sigma {c.sigma_estimated:.3g} {unit} (a priori "
                       f"{c.sigma_prior:.3g} {unit}, {ratio:.2f}x; redundancy {c.redundancy:.1f})")
        else:
            out.append(f"{text}: sigma {c.sigma_prior:.3g} {unit} a priori ({c.note})")
    return out
