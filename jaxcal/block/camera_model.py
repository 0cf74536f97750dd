"""Which camera model a block supports: additional parameters tested the photogrammetric way.

Self-calibration adds parameters to the camera model only where the block determines them and
they are significant (Ackermann 1980, selection, determinability and significance of additional
parameters). `select_camera_model(prep, adjust, camera_model="auto")`:

1. adjusts the block once in the largest photogrammetric set, BROWN (c, xp, yp, K1, K2, K3, P1,
   P2, B1, B2; jaxcal.camera.brown), and tests every additional parameter by t = value / sigma
   against the two-sided Student-t critical value at `alpha` with the adjustment's redundancy
   as degrees of freedom. The parameters are named as in the COLMAP models they end up in: k2,
   k3, p1, p2 (OpenCV's decentering: BROWN's P1 is OpenCV's p2 and P2 is p1), b1 (affinity:
   BROWN's B1 = fx - fy in OpenCV terms) and b2 (shear). Where BROWN cannot be adjusted the
   test falls back to FULL_OPENCV (k4..k6 held; no b2 there).
2. walks up a ladder of nested COLMAP models, SIMPLE_RADIAL (f, cx, cy, k) -> RADIAL (+ k2) ->
   OPENCV (+ fy, i.e. b1, and p1, p2) -> FULL_OPENCV (+ k3; its rational terms k4..k6 are held
   at zero, since at zero they are linear combinations of k1..k3 and so not determinable), and
   uses the smallest candidate whose omitted parameters (those only larger candidates hold) are
   all insignificant. Candidates are adjusted from the smallest up to that one, each warm-started
   from the last solution, so the check points (if any) show what the smaller models lose; the
   larger ones are not adjusted, their extra parameters being insignificant.
3. grids the used model's tie residuals over the sensor (`PATTERN_CELLS` x `PATTERN_CELLS`
   cells per camera): a cell whose mean residual vector exceeds `PATTERN_Z` standard errors is a
   systematic image deformation that the model does not describe.

Only models that `jaxcal.io.colmap.write_colmap` can write (COLMAP's own, listed in
`jaxcal.io.colmap.COLMAP_MODEL_NAMES`) are on the ladder, so the result can be exported to
COLMAP as is; BROWN only serves the test. A significant shear b2 has no COLMAP model and is
reported as a warning.

Conversions between models (jaxcal.camera.conversions.convert) are exact where the target
contains the source and a least-squares refit over the image otherwise; BROWN maps exactly to
and from Metashape's frame model (k4 = 0), which `convert` knows. Pixel origin is kept as the
block's.
"""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np

#: the additional parameters tested, in the COLMAP/OpenCV convention of the ladder's models
TESTED = ("k2", "k3", "p1", "p2", "b1", "b2")
#: nested COLMAP models, smallest first
LADDER = ("SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV")
#: parameters a model is adjusted without (held at zero): undeterminable at zero
HELD = {"FULL_OPENCV": ("k4", "k5", "k6")}
SIGNIFICANCE_MODEL = "BROWN"
FALLBACK_SIGNIFICANCE_MODEL = "FULL_OPENCV"
#: BROWN's names -> the tested names (P1 multiplies r^2 + 2 x^2 in x, as OpenCV's p2)
_BROWN_NAMES = {"K2": "k2", "K3": "k3", "P1": "p2", "P2": "p1", "B1": "b1", "B2": "b2"}
PATTERN_CELLS = 4
PATTERN_Z = 3.0
#: fewest residuals a cell needs to enter the pattern
PATTERN_MIN_OBS = 10
#: residuals beyond this many robust sigmas are left out of the pattern (a blunder among the
#: tie points would otherwise fake a systematic cell mean)
PATTERN_CLIP = 5.0


def select_camera_model(prep, adjust, *, camera_model: str = "auto", alpha: float = 0.05,
                       progress=None) -> dict:
    """Choose, or impose, the camera model of a block by testing its additional parameters.

    Args:
        prep: the block (jaxcal.block.adjust.PreparedBlock); its problem needs camera_sizes
            (width, height px per intrinsic group) to convert between models.
        adjust: `adjust(prep) -> EstimatedRun` (jaxcal.block.estimation), the caller's whole
            estimated adjustment of a PreparedBlock. For a model with held parameters
            (FULL_OPENCV: k4..k6) it is called as `adjust(prep, refine_intrinsics=names)` when
            it takes that keyword (or **kwargs); otherwise such a model is not adjusted.
        camera_model: "auto" (module docstring) or a registered model name: the block is
            converted to it and adjusted once; `tested` then holds the tested parameters
            that model has, from its own adjustment.
        alpha: two-sided significance of each t-test.
        progress: callable(str) for one line per adjustment, or None.

    Returns:
        dict(used: the model name of the final result; candidates: one dict per adjusted
        model (name, significant_params: its additional parameters with |t| above the critical
        value, check_rmse_m: {x, y, z} m or None without check points, t_stats: {param: t} of
        its additional parameters (b1 = fx - fy for two-focal models), pattern_px: the tie
        residual pattern (px), steps: LM steps of its estimated adjustment); estimation: the
        EstimatedRun of the used model; prep: its PreparedBlock; initial_intrinsics: (n_cam, p)
        the block's initial intrinsics converted to it; tested: {name: {t, significant,
        max_abs_correlation}} over TESTED (only those the test model has); critical_t: the
        critical value; test_model: the model the test ran in (None for an imposed model);
        pattern: {px, z, cell (row, col), camera, significant}; warnings: one-line strings).

    Raises:
        ValueError: unknown model, alpha outside (0, 0.5), no camera_sizes, a conversion
            that fails.
    """
    from ..camera import get_model
    from ..io.colmap import COLMAP_MODEL_NAMES

    if not (0.0 < alpha < 0.5):
        raise ValueError(f"select_camera_model(alpha={alpha}) must be in (0, 0.5).")
    if prep.problem.camera_sizes is None:
        raise ValueError("select_camera_model(prep=...): prep.problem.camera_sizes is None; the "
                         "image width and height (px) are needed to convert camera models.")
    progress = progress or (lambda msg: None)
    warnings: list[str] = []
    memo: dict = {}
    if camera_model != "auto":
        get_model(camera_model)  # ValueError naming the registered models
        if camera_model not in COLMAP_MODEL_NAMES:
            warnings.append(f"{camera_model} is not a COLMAP model: write_colmap cannot write "
                            f"the result")
        if not _can_adjust(camera_model, adjust):
            raise ValueError(f"select_camera_model(camera_model={camera_model!r}): the model holds "
                             f"{list(HELD[camera_model])} at zero, but adjust() takes no "
                             f"refine_intrinsics keyword to hold them.")
        cand, est, p = _adjust_model(prep, camera_model, adjust, None, alpha, progress, memo)
        tested, crit = _table(camera_model, est, alpha)
        used_prep, used_est, used = p, est, camera_model
        candidates, test_model = [cand], None
    else:
        tested, crit, test_model, test_est = _significance(prep, adjust, alpha, progress, warnings,
                                                           memo)
        ladder = _ladder(adjust, warnings)
        if not ladder:
            raise ValueError(f"select_camera_model(camera_model='auto'): none of {list(LADDER)} can "
                             f"be adjusted and written ({'; '.join(warnings)}).")
        significant = {n for n, r in tested.items() if r["significant"]}
        representable = set().union(*(_additional(m) for m in ladder))
        for n in sorted(significant - representable):
            warnings.append(f"{n} is significant (t = {tested[n]['t']:.1f}) but no writable model "
                            f"on the ladder has it: the result is without it")
        need = significant & representable
        if test_model is None:  # untested: the largest model that can be adjusted
            target = ladder[-1]
        else:
            target = next(m for m in ladder if need <= _additional(m))
        candidates = []
        start = None if test_est is None else test_est.run.result.problem
        for m in ladder[:ladder.index(target) + 1]:
            cand, est, p = _adjust_model(prep, m, adjust, start, alpha, progress, memo)
            candidates.append(cand)
            start = est.run.result.problem
        used, used_prep, used_est = target, p, est
    pattern = residual_pattern(used_est.run.result.problem, used_prep.num_tie_obs)
    if pattern["significant"]:
        r, c = pattern["cell"]
        last = PATTERN_CELLS - 1
        where = ("the image corners" if r in (0, last) and c in (0, last)
                 else f"image cell (row {r + 1}, column {c + 1}) of {PATTERN_CELLS} x {PATTERN_CELLS}")
        warnings.append(f"the tie residuals show a systematic pattern of {pattern['px']:.2f} px in "
                        f"{where} ({pattern['z']:.1f} standard errors): the camera model "
                        f"{used} may be too small")
    return dict(used=used, candidates=candidates, estimation=used_est, prep=used_prep,
                initial_intrinsics=memo[used].copy(), tested=tested, critical_t=crit,
                test_model=test_model, pattern=pattern, warnings=warnings)


def _can_adjust(model: str, adjust) -> bool:
    """Whether `adjust` can run `model` (a model with held parameters needs refine_intrinsics)."""
    if model not in HELD:
        return True
    try:
        params = inspect.signature(adjust).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "refine_intrinsics" or p.kind is inspect.Parameter.VAR_KEYWORD
               for p in params)


def _ladder(adjust, warnings) -> tuple:
    """LADDER's models that are registered, writable by write_colmap and adjustable."""
    from ..camera import list_models
    from ..io.colmap import COLMAP_MODEL_NAMES

    known = {m.name for m in list_models()}
    out = []
    for m in LADDER:
        if m not in known or m not in COLMAP_MODEL_NAMES:
            continue
        if not _can_adjust(m, adjust):
            warnings.append(f"{m} is not on the ladder: it needs {list(HELD[m])} held at zero and "
                            f"adjust() takes no refine_intrinsics keyword")
            continue
        out.append(m)
    return tuple(out)


def _additional(model: str) -> set:
    """The TESTED parameters model `model` can represent."""
    from ..camera import get_model

    names = set(get_model(model).param_names)
    if model == "BROWN":
        return set(_BROWN_NAMES.values())
    out = {n for n in ("k2", "k3", "p1", "p2", "b1", "b2") if n in names}
    if {"fx", "fy"} <= names:
        out.add("b1")
    return out


def _significance(prep, adjust, alpha, progress, warnings, memo):
    """(tested table, critical t, test model or None, its EstimatedRun or None)."""
    for m in (SIGNIFICANCE_MODEL, FALLBACK_SIGNIFICANCE_MODEL):
        if not _can_adjust(m, adjust):
            continue
        try:
            p = _converted(prep, m, None, memo)
        except ValueError as e:
            warnings.append(f"the significance test cannot use {m}: {e}")
            continue
        est = _run(p, m, adjust)
        res = est.run.result
        if res.intrinsics_report is None or res.summary.termination in ("nonfinite", "failed",
                                                                       "diverged"):
            warnings.append(f"the significance test in {m} failed ({res.summary.termination}, "
                            f"{'no' if res.intrinsics_report is None else 'with'} covariance)")
            continue
        tested, crit = _table(m, est, alpha)
        progress(f"additional parameters in {m}: " + ", ".join(
            f"{n} t = {r['t']:+.1f}{' *' if r['significant'] else ''}" for n, r in tested.items()))
        return tested, crit, m, est
    warnings.append("the additional parameters could not be tested: the largest model on the "
                    "ladder is used")
    return {}, float("nan"), None, None


def _critical(alpha, est) -> float:
    """Two-sided Student-t critical value at alpha, the run's redundancy as degrees of freedom."""
    from scipy import stats

    cov = est.run.result.covariance
    dof = float(cov.redundancy) if cov is not None else float("inf")
    if not np.isfinite(dof):
        return float(stats.norm.ppf(1.0 - alpha / 2.0))
    return float(stats.t.ppf(1.0 - alpha / 2.0, max(dof, 1.0)))


def _t_stats(model, report) -> dict:
    """{name: (t, max |rho| with the group's other parameters)} of model's additional
    parameters per intrinsic group, the group with the largest |t| kept; b1 = fx - fy for
    two-focal models, BROWN's names mapped to TESTED's."""
    from ..camera import get_model

    md = get_model(model)
    skip = set(md.focal_names) | set(md.principal_point_names) | set(md.metadata_names)
    out: dict = {}
    for g in report or ():
        names = list(g["names"])
        vals, sig = np.asarray(g["values"]), np.asarray(g["sigma"])
        rho = np.asarray(g["correlation"])
        off = np.abs(rho - np.diag(np.diag(rho)))
        row = {}
        for j, n in enumerate(names):
            if n in skip:
                continue
            key = _BROWN_NAMES.get(n, n.lower()) if model == "BROWN" else n
            t = vals[j] / sig[j] if sig[j] > 0 else float("nan")
            row[key] = (float(t), float(off[j].max()) if len(names) > 1 else 0.0)
        if "fx" in names and "fy" in names:
            a, b = names.index("fx"), names.index("fy")
            var = sig[a] ** 2 + sig[b] ** 2 - 2 * rho[a, b] * sig[a] * sig[b]
            t = (vals[a] - vals[b]) / np.sqrt(var) if var > 0 else float("nan")
            row["b1"] = (float(t), float(max(off[a].max(), off[b].max())))
        for k, v in row.items():
            if k not in out or abs(v[0]) > abs(out[k][0]):
                out[k] = v
    return out


def _table(model, est, alpha):
    """(tested table over TESTED, critical value) of one adjustment."""
    crit = _critical(alpha, est)
    ts = _t_stats(model, est.run.result.intrinsics_report)
    table = {n: dict(t=ts[n][0], significant=bool(abs(ts[n][0]) > crit),
                     max_abs_correlation=ts[n][1]) for n in TESTED if n in ts}
    return table, crit


def _run(p, model, adjust):
    """One estimated adjustment of p in `model` (held parameters passed on)."""
    from ..camera import get_model

    if model in HELD:
        free = tuple(n for n in get_model(model).param_names if n not in HELD[model])
        return adjust(p, refine_intrinsics=free)
    return adjust(p)


def _adjust_model(prep, model, adjust, start, alpha, progress, memo):
    """(candidate dict, EstimatedRun, PreparedBlock) of `model`, warm-started from `start`
    (an adjusted problem in any model) or from the block as read."""
    p = _converted(prep, model, start, memo)
    est = _run(p, model, adjust)
    res = est.run.result
    ts = _t_stats(model, res.intrinsics_report)
    crit = _critical(alpha, est)
    has_check = any(r.get("role") == "check" for r in est.run.control)
    rmse = {k: float(v) for k, v in est.run.check_rmse_m.items()} if has_check else None
    pattern = residual_pattern(res.problem, p.num_tie_obs)
    cand = dict(name=model, significant_params=[n for n, v in ts.items() if abs(v[0]) > crit],
                check_rmse_m=rmse, t_stats={n: v[0] for n, v in ts.items()},
                pattern_px=pattern["px"], steps=int(sum(est.steps)))
    chk = ("" if rmse is None else
           ", check RMSE " + " ".join(f"{k} {v:.3f}" for k, v in rmse.items()) + " m")
    progress(f"{model}: rms {res.summary.rms_px:.3f} px{chk}, pattern {pattern['px']:.2f} px, "
             f"{cand['steps']} steps ({res.summary.termination})")
    return cand, est, p


def _convert_params(src: str, params, dst: str, width: float, height: float) -> np.ndarray:
    """One intrinsic group's parameters of `src` in `dst` (same pixel origin). BROWN goes
    through METASHAPE_FRAME (exact both ways with k4 = 0; a k4 is dropped)."""
    from ..camera.conversions import convert

    p = np.asarray(params, np.float64)
    if src == dst:
        return p.copy()
    if dst == "BROWN":
        ms = p if src == "METASHAPE_FRAME" else convert(
            src, p, "METASHAPE_FRAME", width=width, height=height).params
        f, cx, cy, b1, b2, k1, k2, k3, _k4, p1, p2, w, h = ms
        return np.array([f, w / 2 + cx, h / 2 + cy, k1, k2, k3, p1, p2, b1, b2])
    if src == "BROWN":
        c, xp, yp, k1, k2, k3, p1, p2, b1, b2 = p
        ms = np.array([c, xp - width / 2, yp - height / 2, b1, b2, k1, k2, k3, 0.0, p1, p2,
                       float(width), float(height)])
        return ms if dst == "METASHAPE_FRAME" else convert(
            "METASHAPE_FRAME", ms, dst, width=width, height=height).params
    return np.asarray(convert(src, p, dst, width=width, height=height).params, np.float64)


def _convert_intrinsics(problem, model: str):
    """((n_cam, p) intrinsics of `problem` in `model`, the model's parameter count)."""
    from ..camera import get_model

    src = problem.model
    intr = np.asarray(problem.intrinsics, np.float64)
    sizes = np.asarray(problem.camera_sizes, np.float64).reshape(-1, 2)
    out = np.stack([_convert_params(src, intr[g], model, sizes[g, 0], sizes[g, 1])
                    for g in range(intr.shape[0])])
    return out, get_model(model).num_params


def _converted(prep, model: str, start=None, memo=None):
    """prep in `model`: problem and initial converted, the intrinsic-prior slot resized with
    zero information; initial warm-started from `start`'s poses, points and intrinsics.
    memo: {model: the block's initial intrinsics in it}, filled as they are converted."""
    memo = {} if memo is None else memo
    if model not in memo:
        memo[model] = _convert_intrinsics(prep.initial, model)[0]
    base = memo[model]
    k = base.shape[1]

    def to_model(problem, intr, state=None):
        changes = dict(model=model, intrinsics=intr.copy())
        if state is not None:
            changes.update(quat_wxyz=np.asarray(state.quat_wxyz, np.float64).copy(),
                           translation=np.asarray(state.translation, np.float64).copy(),
                           points=np.asarray(state.points, np.float64).copy())
        if problem.intrinsic_prior_mean is not None:
            changes.update(intrinsic_prior_mean=intr.copy(), intrinsic_prior_cov=np.tile(
                np.diag(np.full(k, np.inf)), (intr.shape[0], 1, 1)))
        return problem.replace(**changes)

    if start is None:
        initial = to_model(prep.initial, base)
    else:
        try:
            intr = _convert_intrinsics(start, model)[0]
        except ValueError:  # a refit can fail where the start's distortion folds over the
            intr = base     # image: its poses and points still start the run, the block's
        initial = to_model(prep.initial, intr, start)  # intrinsics as read the camera
    if prep.problem is prep.initial and start is None:
        problem = initial
    elif (prep.problem.model == prep.initial.model
          and np.array_equal(prep.problem.intrinsics, prep.initial.intrinsics)):
        problem = to_model(prep.problem, base)
    else:
        problem = to_model(prep.problem, _convert_intrinsics(prep.problem, model)[0])
    return dataclasses.replace(prep, problem=problem, initial=initial)


def residual_pattern(problem, num_tie_obs: int, cells: int = PATTERN_CELLS) -> dict:
    """The systematic part of the tie-point image residuals over the sensor.

    The first `num_tie_obs` observations (the tie points; the control's markers follow them)
    that take part (finite sigma, valid projection, within PATTERN_CLIP robust sigmas) are
    binned into `cells` x `cells` cells of each intrinsic group's image (camera_sizes). Per
    cell the mean residual vector (projected - observed, px) and z = |mean| / its standard
    error (pooled over u and v); cells with fewer than PATTERN_MIN_OBS residuals are left out.

    Returns:
        dict(px: the largest mean residual length of the cells whose z exceeds PATTERN_Z, or
        of all cells when none does (px; NaN without cells), z, cell: (row, column) from the
        top left, camera: the intrinsic group, significant: z > PATTERN_Z).
    """
    from ..ba.result import project_all

    n = int(num_tie_obs)
    uv, valid = project_all(problem)
    obs = np.asarray(problem.obs_pixels, np.float64)[:n]
    e = uv[:n] - obs
    sigma = (np.ones(problem.num_observations) if problem.obs_sigma_px is None
             else np.asarray(problem.obs_sigma_px, np.float64))[:n]
    ok = np.asarray(valid)[:n] & np.isfinite(sigma) & np.all(np.isfinite(e), axis=1)
    none = dict(px=float("nan"), z=float("nan"), cell=(0, 0), camera=0, significant=False)
    if not ok.any():
        return none
    s = 1.4826 * float(np.median(np.abs(e[ok])))
    if s > 0:
        ok &= np.all(np.abs(e) <= PATTERN_CLIP * s, axis=1)
    cam = np.asarray(problem.image_camera)[np.asarray(problem.obs_image)[:n]]
    size = np.asarray(problem.camera_sizes, np.float64).reshape(-1, 2)[cam]
    col = np.clip((obs[:, 0] / size[:, 0] * cells).astype(np.int64), 0, cells - 1)
    row = np.clip((obs[:, 1] / size[:, 1] * cells).astype(np.int64), 0, cells - 1)
    rows = []
    for g in np.unique(cam[ok]):
        for r in range(cells):
            for c in range(cells):
                sel = ok & (cam == g) & (row == r) & (col == c)
                k = int(sel.sum())
                if k < PATTERN_MIN_OBS:
                    continue
                m = e[sel].mean(axis=0)
                se = np.sqrt(0.5 * np.sum(e[sel].var(axis=0, ddof=1)) / k)
                z = float(np.hypot(*m) / se) if se > 0 else float("inf")
                rows.append((float(np.hypot(*m)), z, (r, c), int(g)))
    if not rows:
        return none
    sig = [x for x in rows if x[1] > PATTERN_Z]
    px, z, cell, g = max(sig or rows, key=lambda x: x[0])
    return dict(px=px, z=z, cell=cell, camera=g, significant=z > PATTERN_Z)
