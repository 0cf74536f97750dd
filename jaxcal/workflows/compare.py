"""One real block re-adjusted under several calibration strategies (`jaxcal compare`).

Strategies (those the inputs allow; the others are listed as skipped with the reason):

- ``self-calibration``: every intrinsic of the block's camera model refined;
- ``reduced self-calibration``: f, k1, k2 only (principal point and the rest held);
- ``EXIF nominal fixed``: focal from EXIF (sfm.json's camera prior), principal point at the
  image centre, no distortion, held;
- ``pre-calibration fixed`` / ``pre-calibration prior`` (with --calibration);
- ``transferred from half``: the block is split in two along its longer axis; the first half is
  self-calibrated as a free network on its own observations (the second half's excluded), and
  that calibration is then held on the whole block: the honest real-data stand-in for a
  pre-calibration when no lab one exists.

Every strategy is the same problem structure (jaxcal.block.adjust), so all runs share one
compiled solver. Each gets check-point errors (the file's check points, else leave-one-out over
the GCPs, started from the strategy's solution with all GCPs; converged to 1e-10, so the start
does not matter: jaxcal.block.adjust), a paraboloid dome fit of the
check-point height errors (>= 5 points), the height difference surface of its tie points minus
the first strategy's, gridded (a dome or bowl shows even without check points), intrinsics with
sigma, f-k1 correlation, and the recommendation: sentences computed from these numbers, with a
paired test so that small differences are called not significant.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from ..report.metrics import dome_amplitude_m, fit_paraboloid


def _names(model):
    from ..camera import get_model

    return list(get_model(model).param_names)


def _focal_k(names):
    f = [n for n in names if n in ("f", "fx", "fy")]
    k1 = next((n for n in names if n in ("k1", "k")), None)
    k2 = "k2" if "k2" in names else None
    return f, k1, k2


def resolve_block(block_dir):
    """(model_dir, exif_prior or None, images_total or None) of an sfm output folder (sfm.json
    + sparse/) or a COLMAP model folder."""
    block_dir = Path(block_dir)
    sj = block_dir / "sfm.json"
    if sj.is_file():
        d = json.loads(sj.read_text())
        model = Path(d.get("colmap_model") or "")
        if not model.is_dir():
            cands = sorted((block_dir / "sparse").glob("*/"))
            if not cands:
                raise ValueError(f"BLOCK {block_dir}: sfm.json names no COLMAP model and sparse/ is empty.")
            model = cands[0]
        prior = d.get("camera_prior") or {}
        return model, (prior if prior.get("focal_px") else None), d.get("images_total")
    if not block_dir.is_dir():
        raise ValueError(f"BLOCK {block_dir} is not a folder; give an sfm output folder or a COLMAP model folder.")
    return block_dir, None, None


def _split_half(problem):
    """Image indices of the second half of the block along its longer axis of camera centres."""
    from ..ba.gauge import projection_centres

    c = projection_centres(problem.quat_wxyz, problem.translation)[:, :2]
    c = c - c.mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    s = c @ vt[0]
    return np.flatnonzero(s > np.median(s))


def _check_errors(prep, run, loo_rows):
    """(rows with dx/dy/dz per check, source) from the file's checks or leave-one-out."""
    chk = [r for r in run.control if r["role"] == "check"]
    if chk:
        return chk, "check points"
    if loo_rows:
        return loo_rows, "leave-one-out"
    return [], "none"


def _rmse(rows):
    if not rows:
        return {"x": None, "y": None, "z": None}
    d = np.array([[r["dx_m"], r["dy_m"], r["dz_m"]] for r in rows])
    r = np.sqrt(np.mean(d ** 2, axis=0))
    return {"x": float(r[0]), "y": float(r[1]), "z": float(r[2])}


def compare_block(block_dir, out_dir, *, gcp, calibration=None, check=(), overwrite=False,
                  progress=None, gcp_accuracy=None, snooping=True, snooping_alpha=0.001,
                  camera_model=None) -> dict:
    """Run every available strategy on the block and write compare.json, compare.md,
    compare.html and the PNGs into `out_dir` (built aside, swapped in whole). The observation
    groups' sigmas and the blunders are estimated once, on the self-calibration
    (jaxcal.block.estimation; gcp_accuracy, snooping, snooping_alpha; camera_model: the
    camera-model selection of jaxcal.block.camera_model), and every strategy and leave-one-out
    run reuses those weights, rejections and the solution as its start."""
    from .._fileio import OutputFolder
    from ..block.adjust import block_options
    from .block import adjust_block, load_block

    progress = progress or (lambda msg: None)
    folder = OutputFolder(out_dir, overwrite)
    folder.check()
    t_all = time.perf_counter()
    model_dir, exif, total = resolve_block(block_dir)
    block = load_block(model_dir, gcp=gcp, check=check, images_total=total, progress=progress,
                       gcp_accuracy=gcp_accuracy)
    est_outcome = adjust_block(block, refine_intrinsics="all", snooping=snooping,
                               alpha=snooping_alpha, camera_model=camera_model,
                               progress=progress)
    est = est_outcome["estimation"]
    prep = block.prep
    p0 = prep.problem
    names = _names(p0.model)
    strategies, skipped = _strategies(p0, names, exif, calibration)
    n_gcp = sum(1 for r in est.run.roles.values() if r in ("gcp", "2d"))
    has_checks = any(r == "check" for r in est.run.roles.values())
    ctx = _StrategyContext(
        prep=prep, est=est, names=names, options=block_options(),
        weights=dict(sigma_factors=est.sigma_factors, excluded_obs=est.excluded_obs,
                     start=est.run.result.problem),
        do_loo=not has_checks and n_gcp >= 4,
        width=float(max(np.ptp(np.asarray(p0.points)[:prep.num_tie_points, :2], axis=0))),
        centre=np.asarray(p0.points)[:prep.num_tie_points, :2].mean(0),
        first_name=strategies[0]["name"])
    results = []
    first_pts = None
    for i, st in enumerate(strategies):
        row, pts = _run_strategy(ctx, i, st, first_pts)
        if first_pts is None:
            first_pts = pts
        results.append(row)
        progress(f"{st['name']}: check RMSE ({row['check_source']}) " + ", ".join(
            f"{a} {_m(row['check_rmse_m'][a])}" for a in "xyz") + f" m; {row['termination']}; "
            f"{row['time_s']:.1f} s")
    rec = recommendation(results)
    with folder as tmp:
        out = {"block": str(block_dir), "model_dir": str(model_dir), "gcp": str(gcp), "crs": block.crs,
               "strategies": [{k_: v for k_, v in r.items() if not k_.startswith("_")} for r in results],
               "recommendation": rec, "skipped": skipped,
               "variance_components": [c.to_json() for c in est.components],
               "gcp_accuracy": block.gcp_accuracy,
               "snooping": {"enabled": est.snooping, "alpha": est.alpha,
                            "rejections": [r.to_json() for r in est.rejections]},
               "lm_steps_estimation": list(est.steps),
               "warnings": list(block.diagnosis.warnings if block.diagnosis else []) + block.notes}
        _write_compare(tmp, out, results, names, first_pts, t_all)
    return out


def _strategies(p0, names, exif, calibration) -> tuple[list, list]:
    """(strategies the inputs allow, skipped ones with the reason), in the module docstring's
    order; each strategy a dict(name, refine[, intrinsics, prior, half])."""
    fnames, k1, k2 = _focal_k(names)
    n_cam, k = p0.intrinsics.shape
    calib = None
    if calibration is not None:
        from ..io.calibration import apply_calibration, load_calibration

        calib = load_calibration(calibration)
        pc_fixed, _ = apply_calibration(p0, calib, "fixed")
        pc_prior, pc_refine = apply_calibration(p0.replace(intrinsic_prior_mean=None, intrinsic_prior_cov=None),
                                                calib, "prior")
    strategies, skipped = [], []
    strategies.append(dict(name="self-calibration", refine="all"))
    red = tuple(n for n in fnames + [k1, k2] if n)
    if len(red) < len(names):
        strategies.append(dict(name="reduced self-calibration", refine=red))
    else:
        skipped.append({"name": "reduced self-calibration", "why": f"the model {p0.model} has no more than f, k1, k2"})
    if exif:
        nominal = np.zeros((n_cam, k))
        w, h = np.asarray(p0.camera_sizes, float)[0]
        for n in fnames:
            nominal[:, names.index(n)] = exif["focal_px"]
        for n, v in (("cx", w / 2), ("cy", h / 2)):
            if n in names:
                nominal[:, names.index(n)] = v
        strategies.append(dict(name="EXIF nominal fixed", refine=(), intrinsics=nominal))
    else:
        skipped.append({"name": "EXIF nominal fixed", "why": "no EXIF camera prior (BLOCK is not an sfm output)"})
    if calib is not None:
        strategies.append(dict(name="pre-calibration fixed", refine=(), intrinsics=pc_fixed.intrinsics))
        strategies.append(dict(name="pre-calibration prior", refine=pc_refine, intrinsics=pc_prior.intrinsics,
                               prior=(pc_prior.intrinsic_prior_mean, pc_prior.intrinsic_prior_cov)))
    else:
        skipped.append({"name": "pre-calibration fixed / prior", "why": "no --calibration given"})
    strategies.append(dict(name="transferred from half", refine=(), half=True))
    return strategies, skipped


@dataclasses.dataclass(frozen=True)
class _StrategyContext:
    """What every strategy's run shares: the prepared block, the estimation whose weights,
    rejections and solution each run reuses, and the dome fit's centre and width (m)."""

    prep: object
    est: object
    names: list
    options: object
    weights: dict
    do_loo: bool
    width: float
    centre: np.ndarray
    first_name: str


def _run_strategy(ctx: _StrategyContext, i: int, st: dict, first_pts) -> tuple[dict, np.ndarray]:
    """One strategy's run, leave-one-out, dome fit and intrinsics: (its results row, its tie
    points). `first_pts`: the first strategy's tie points (None for the first itself)."""
    from ..block.adjust import leave_one_out, run_block

    prep, est, weights, options = ctx.prep, ctx.est, ctx.weights, ctx.options
    p0 = prep.problem
    t0 = time.perf_counter()
    intr = st.get("intrinsics")
    note = ""
    if st.get("half"):
        half = _split_half(p0)
        sub = run_block(prep, est.run.roles, refine_intrinsics="all",
                        options=dataclasses.replace(options, covariance=False),
                        exclude_images=half, **weights)
        intr = sub.result.problem.intrinsics
        note = (f"intrinsics self-calibrated on {p0.num_images - len(half)} of {p0.num_images} images "
                f"({sub.result.summary.termination}), then held on the whole block")
    if i == 0:  # the self-calibration is the estimated run itself
        run = est.run
    else:
        run = run_block(prep, est.run.roles, refine_intrinsics=st["refine"], options=options,
                        intrinsics=intr, intrinsic_prior=st.get("prior"), **weights)
    loo_rows = []
    if ctx.do_loo:
        loo_rows, _, _ = leave_one_out(prep, refine_intrinsics=st["refine"],
                                       options=dataclasses.replace(options, covariance=False),
                                       intrinsics=intr, intrinsic_prior=st.get("prior"),
                                       roles=est.run.roles,
                                       **dict(weights, start=run.result.problem))
    rows, src = _check_errors(prep, run, loo_rows)
    res = run.result
    pts = np.asarray(res.problem.points)[:prep.num_tie_points]
    dz = pts[:, 2] - (pts if first_pts is None else first_pts)[:, 2]
    dome_src, amp = None, None
    if len(rows) >= 5:
        xy = np.array([prep.xyz[prep.names.index(r["name"])][:2] for r in rows])
        fit = fit_paraboloid(xy, [r["dz_m"] for r in rows], ctx.centre)
        amp, dome_src = dome_amplitude_m(fit["d"], ctx.width), f"check points ({len(rows)})"
    elif i > 0:
        ok = np.isfinite(dz)
        fit = fit_paraboloid(first_pts[ok, :2], dz[ok], ctx.centre)
        amp = dome_amplitude_m(fit["d"], ctx.width)
        dome_src = f"tie-point heights minus {ctx.first_name} ({int(ok.sum())} points)"
    intr_v, intr_s, corr, g0 = _intrinsics_row(res, ctx.names)
    row = dict(
        name=st["name"], check_rmse_m=_rmse(rows), check_source=src, num_checks=len(rows),
        dome_amplitude_m=amp, dome_source=dome_src, intrinsics=intr_v, intrinsics_sigma=intr_s,
        corr_f_k1=corr, rms_px=_tie_rms(prep, res.problem),
        warnings=list(g0["warnings"]) if g0 is not None else [], termination=res.summary.termination,
        check_rows=rows, note=note, time_s=time.perf_counter() - t0,
        _dz=dz, _calib=_calibration(res, ctx.names, g0))
    return row, pts


def _intrinsics_row(res, names) -> tuple[dict, dict, float | None, dict | None]:
    """(value per parameter, sigma per parameter or None, f-k1 correlation or None, the
    intrinsics report of group 0) of an adjusted block."""
    fnames, k1, _ = _focal_k(names)
    intr_v, intr_s, corr = {}, {}, None
    g0 = next((g for g in res.intrinsics_report or [] if g["camera"] == 0), None)
    for j, n in enumerate(names):
        intr_v[n] = float(res.problem.intrinsics[0, j])
        intr_s[n] = None
    if g0 is not None:
        for n, s_ in zip(g0["names"], g0["sigma"]):
            intr_s[n] = float(s_)
        if fnames and k1 and fnames[0] in g0["names"] and k1 in g0["names"]:
            corr = float(np.asarray(g0["correlation"])[g0["names"].index(fnames[0]), g0["names"].index(k1)])
    return intr_v, intr_s, corr, g0


def _write_compare(tmp: Path, out: dict, results: list, names, first_pts, t_all: float) -> None:
    """The figures, per-strategy calibrations and compare.json/.md/.html into `tmp`; `out`
    gets num_compiled and time_s (since `t_all`, figures included) as its last keys."""
    from .. import ba
    from .._fileio import atomic_write_json, atomic_write_text
    from ..report import block_plots as bp
    from ..report.html import write_html

    figs = {}
    xy_tie = first_pts[:, :2]
    for r in results[1:]:
        fn = f"height_diff_{_slug(r['name'])}.png"
        bp.plot_height_difference(xy_tie, r["_dz"], tmp / fn,
                                  f"Tie-point heights: {r['name']} minus {results[0]['name']}")
        figs[r["name"]] = fn
    bp.plot_strategy_intrinsics([r["name"] for r in results], names,
                                np.array([[r["intrinsics"][n] for n in names] for r in results]),
                                np.array([[np.nan if r["intrinsics_sigma"][n] is None else r["intrinsics_sigma"][n]
                                           for n in names] for r in results]), tmp / "intrinsics.png")
    bp.plot_check_errors([r["name"] for r in results],
                         np.array([[np.nan if r["check_rmse_m"][a] is None else r["check_rmse_m"][a]
                                    for a in "xyz"] for r in results]), tmp / "check_errors.png")
    for r in results:
        atomic_write_json(tmp / "calibrations" / f"{_slug(r['name'])}.json", r["_calib"])
    out.update(num_compiled=ba.num_compiled(), time_s=time.perf_counter() - t_all)
    md = compare_markdown(out, figs)
    atomic_write_json(tmp / "compare.json", out)
    atomic_write_text(tmp / "compare.md", md)
    write_html(tmp / "compare.html", md, tmp, "jaxcal compare")


def _tie_rms(prep, p) -> float:
    """Reprojection RMS (px) of the tie-point observations (GCP image observations left out)."""
    from ..ba.result import project_all

    uv, _ = project_all(p)
    n = prep.num_tie_obs
    e = uv[:n] - np.asarray(p.obs_pixels)[:n]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def _calibration(res, names, g0) -> dict:
    """The strategy's camera as a jaxcal calibration.json (for `jaxcal calib-diff`)."""
    from ..io.calibration import calibration_dict_from_params

    from ..block.report import group_sigma_cov

    p = res.problem
    sigma, cov = group_sigma_cov(names, g0)
    w, h = np.asarray(p.camera_sizes)[0]
    return calibration_dict_from_params(p.model, int(w), int(h), np.asarray(p.intrinsics)[0],
                                        pixel_origin="colmap", sigma=sigma, covariance=cov,
                                        rms_px=float(res.summary.rms_px), source="jaxcal compare")


def recommendation(results) -> list:
    """Sentences computed from the strategies' numbers (module docstring)."""
    from scipy import stats

    out = []
    ranked = [r for r in results if r["num_checks"] >= 1 and r["check_rmse_m"]["z"] is not None]
    if len(ranked) >= 2:
        ranked = sorted(ranked, key=lambda r: np.sqrt(sum(r["check_rmse_m"][a] ** 2 for a in "xyz")))
        a, b = ranked[0], ranked[1]
        ra = np.sqrt(sum(a["check_rmse_m"][x] ** 2 for x in "xyz"))
        rb = np.sqrt(sum(b["check_rmse_m"][x] ** 2 for x in "xyz"))
        ea = {r["name"]: r["dx_m"] ** 2 + r["dy_m"] ** 2 + r["dz_m"] ** 2 for r in a["check_rows"]}
        eb = {r["name"]: r["dx_m"] ** 2 + r["dy_m"] ** 2 + r["dz_m"] ** 2 for r in b["check_rows"]}
        common = sorted(set(ea) & set(eb))
        p = None
        if len(common) >= 3:
            p = float(stats.ttest_rel([ea[n] for n in common], [eb[n] for n in common]).pvalue)
        s = (f"'{a['name']}' has the lowest 3-D check-point RMSE ({ra:.3f} m over {a['num_checks']} "
             f"{a['check_source']}); next is '{b['name']}' ({rb:.3f} m).")
        if p is None:
            s += f" With {len(common)} common check points the difference cannot be tested."
        elif p < 0.05:
            s += f" The difference is significant (paired t-test on squared errors, p = {p:.3g})."
        else:
            s += (f" The difference is not significant (paired t-test on squared errors over "
                  f"{len(common)} points, p = {p:.2f}): the check points cannot tell these strategies apart.")
        out.append(s)
        rms_min = min(r["rms_px"] for r in results)
        if a["rms_px"] > 2 * rms_min:
            out.append(f"But '{a['name']}' reprojects the tie points to {a['rms_px']:.2f} px RMS against "
                       f"{rms_min:.2f} px for the best-fitting strategy: its camera model does not fit "
                       f"these images, and its check-point figure rests on {a['num_checks']} points only.")
        worst = ranked[-1]
        rw = np.sqrt(sum(worst["check_rmse_m"][x] ** 2 for x in "xyz"))
        if worst is not b and rw > 2 * ra:
            out.append(f"'{worst['name']}' is the worst ({rw:.3f} m, {rw / max(ra, 1e-12):.1f}x the best).")
    else:
        out.append("No check points and fewer than 4 GCPs for leave-one-out: the strategies cannot be "
                   "ranked by accuracy; compare their height-difference surfaces and intrinsics instead.")
    for r in results:
        if r["corr_f_k1"] is not None and abs(r["corr_f_k1"]) > 0.9:
            out.append(f"In '{r['name']}' f and k1 are correlated (rho = {r['corr_f_k1']:+.2f}): this block "
                       f"cannot separate them, so its f is not a camera property to carry to other blocks.")
    for r in results[1:]:
        if r["dome_amplitude_m"] is not None and r["dome_source"] and r["dome_source"].startswith("tie"):
            a = r["dome_amplitude_m"]
            dz = r["_dz"]
            spread = float(np.nanstd(dz))
            if abs(a) > 3 * max(spread * 0.1, 1e-6) and abs(a) > 0.01:
                out.append(f"'{r['name']}' differs from '{results[0]['name']}' by a "
                           f"{'dome' if a > 0 else 'bowl'} of {abs(a):.3f} m centre-to-edge in the tie-point "
                           f"heights (std of the difference {spread:.3f} m).")
    return out


def compare_markdown(out, figs) -> str:
    L = ["# jaxcal compare: calibration strategies on one block", "",
         f"Block: {out['block']}; GCPs: {out['gcp']} ({out['crs']}). {len(out['strategies'])} strategies, "
         f"{out['num_compiled']} compiled solver(s), {out['time_s']:.0f} s.", "", "## Recommendation", ""]
    L += [f"- {s}" for s in out["recommendation"]] + [""]
    L += ["## Strategies", "", "| strategy | check RMSE X m | Y m | Z m | checks | dome m | f-k1 rho | tie RMS px |",
          "|---|---|---|---|---|---|---|---|"]
    for r in out["strategies"]:
        c = r["check_rmse_m"]
        L.append(f"| {r['name']} | {_m(c['x'])} | {_m(c['y'])} | {_m(c['z'])} | {r['num_checks']} ({r['check_source']}) | "
                 f"{_m(r['dome_amplitude_m'])} | {_m(r['corr_f_k1'], '{:+.2f}')} | {r['rms_px']:.3f} |")
    L += ["", "Dome: centre-to-edge amplitude of a paraboloid fit (> 0 dome, < 0 bowl); source per strategy "
          "in compare.json (check points when >= 5, else tie-point heights minus the first strategy).", "",
          "![check errors](check_errors.png)", "", "![intrinsics](intrinsics.png)", "",
          "Each strategy's camera is in calibrations/<strategy>.json: `jaxcal calib-diff A.json B.json` "
          "tests whether two of them differ.", ""]
    for r in out["strategies"]:
        if r["name"] in figs:
            L += [f"![{r['name']}]({figs[r['name']]})", ""]
    if out["skipped"]:
        L += ["## Not run", ""] + [f"- {s['name']}: {s['why']}" for s in out["skipped"]] + [""]
    strat_w = [f"{r['name']}: {w}" for r in out["strategies"] for w in r.get("warnings", [])]
    if out["warnings"] or strat_w:
        L += ["## Warnings", ""] + [f"- {w}" for w in out["warnings"] + strat_w] + [""]
    return "\n".join(L)


def _m(v, fmt="{:.3f}"):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def _slug(s):
    return "".join(c if c.isalnum() else "_" for c in s.lower()).strip("_")
