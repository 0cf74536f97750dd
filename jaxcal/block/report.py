"""The quality report of an adjusted real block: report.json, report.md, report.html and PNGs.

`block_report(block, outcome)` computes every number (pure: no files); `write_block_report`
writes the files. Each sentence of report.md is computed from the numbers beside it and printed
only when they support it (an RMS increase is explained by the share of the prior terms in the
cost; an intrinsic far from its initial value is flagged with its figure; |rho| > 0.9 is warned).
Contract keys of report.json: images_total, images_registered, num_points, num_observations,
rms_px, crs, intrinsics, intrinsics_sigma, control [{name, role, dx_m, dy_m, dz_m, reproj_px,
n_images, status (gcp, check, 2d, rejected), w, redundancy, reason}], check_rmse_m {x, y, z},
variance_components [{group, sigma_prior, sigma_estimated, redundancy, determined}],
camera_model {used, candidates [{name, significant_params, check_rmse_m}]}.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._json import to_json

FAR_PERCENT = 5.0  # an intrinsic that moved more than this (%) from its initial value is flagged


def group_sigma_cov(names, g0):
    """(sigma (p,), covariance (p, p)) in the model's parameter order `names` from one group of
    BundleResult.intrinsics_report (held parameters 0); (None, None) without a report."""
    if g0 is None:
        return None, None
    sigma = np.zeros(len(names))
    cov = np.zeros((len(names), len(names)))
    idx = [names.index(n) for n in g0["names"]]
    sigma[idx] = g0["sigma"]
    cov[np.ix_(idx, idx)] = np.asarray(g0["correlation"]) * np.outer(g0["sigma"], g0["sigma"])
    return sigma, cov


def _intrinsic_tables(block, result):
    from ..camera import get_model

    model = get_model(result.problem.model)
    names = list(model.param_names)
    n_cam = result.problem.num_cameras
    vals = np.asarray(result.problem.intrinsics, np.float64)
    sig = np.full_like(vals, np.nan)
    corr = {}
    for g in result.intrinsics_report or []:
        for n, s in zip(g["names"], g["sigma"]):
            sig[g["camera"], names.index(n)] = s
        corr[g["camera"]] = (list(g["names"]), np.asarray(g["correlation"]))

    def key(n, c):
        return n if n_cam == 1 else f"{n}[{c}]"

    intr = {key(n, c): float(vals[c, i]) for c in range(n_cam) for i, n in enumerate(names)}
    intr_sig = {key(n, c): (None if not np.isfinite(sig[c, i]) else float(sig[c, i]))
                for c in range(n_cam) for i, n in enumerate(names)}
    rows = []
    init = np.asarray(block.initial_intrinsics, np.float64)
    for c in range(n_cam):
        for i, n in enumerate(names):
            a, b = init[c, i], vals[c, i]
            pct = 100.0 * (b - a) / abs(a) if abs(a) > 1e-12 else None
            rows.append(dict(name=key(n, c), initial=float(a), adjusted=float(b),
                             percent=None if pct is None else float(pct),
                             sigma=intr_sig[key(n, c)],
                             sigmas_from_initial=(None if not np.isfinite(sig[c, i]) or sig[c, i] <= 0
                                                  else float(abs(b - a) / sig[c, i]))))
    return intr, intr_sig, rows, corr


def _cost_shares(block, result):
    """0.5 * sum of squared weighted residuals per term (tie reprojection, GCP image
    observations, GCP coordinates, camera positions, intrinsics) at the solution."""
    from ..ba.result import project_all

    prep = block.prep
    p = result.problem
    uv, _ = project_all(p)
    sig = np.asarray(p.obs_sigma_px if p.obs_sigma_px is not None else np.ones(p.num_observations))
    r2 = np.sum(((uv - p.obs_pixels) / sig[:, None]) ** 2, axis=1)
    r2 = np.where(np.isfinite(sig), r2, 0.0)
    out = {"tie_reprojection": 0.5 * float(np.sum(r2[:prep.num_tie_obs])),
           "gcp_image_observations": 0.5 * float(np.sum(r2[prep.num_tie_obs:]))}
    if p.gcp_point is not None and len(p.gcp_point):
        d = (np.asarray(p.points)[p.gcp_point] - p.gcp_xyz) / p.gcp_sigma
        out["gcp_coordinates"] = 0.5 * float(np.sum(np.where(np.isfinite(d), d, 0.0) ** 2))
    if p.position_prior_xyz is not None:
        from ..ba.gauge import projection_centres

        c = projection_centres(p.quat_wxyz, p.translation)
        d = (c - p.position_prior_xyz) / p.position_prior_sigma
        out["camera_positions"] = 0.5 * float(np.sum(np.where(np.isfinite(d), d, 0.0) ** 2))
    return out


def _control_rows(run, est):
    """The control table with each point's status, normalised residual, redundancy, the reason
    of a rejection and its marker observations (from the estimated run, when there is one)."""
    rows = []
    why = {}
    for r in (est.rejections if est is not None else []):
        why.setdefault(r.point, []).append(r.reason)
    for r in run.control:
        t = (est.point_tests.get(r["name"]) if est is not None else None) or {}
        status = r["role"]
        reason = None
        if status == "rejected":  # (a kept point's rejected markers are listed, not a reason)
            reason = "; ".join(why.get(r["name"], [])) or "rejected"
        markers = [m for m in (est.markers if est is not None else []) if m["point"] == r["name"]]
        rows.append(dict(r, status=status, w=t.get("w"), w_over_critical=t.get("w_over_critical"),
                         redundancy=(t.get("redundancy") if t.get("rows") else None),
                         reason=reason, markers=markers,
                         markers_rejected=[m["image"] for m in markers if m["status"] == "rejected"]))
    return rows


def _camera_model_section(outcome, res):
    """report.json's camera_model: the auto selection's candidates, or the model used with its
    significant additional parameters (|t| beyond the two-sided 5 % Student-t value)."""
    cam = outcome.get("camera_model")
    if cam:
        return {"used": cam["used"], "candidates": cam["candidates"],
                "tested": cam.get("tested"), "warnings": cam.get("warnings", [])}
    from scipy import stats

    sig = []
    red = (res._cov or {}).get("redundancy")
    crit = float(stats.t.ppf(0.975, max(float(red or 1e6), 1.0)))
    for g in res.intrinsics_report or []:
        sig += [n for n, t in zip(g["names"], g["t_stat"]) if np.isfinite(t) and abs(t) > crit]
    rmse = None
    if any(r["role"] == "check" for r in outcome["run"].control):
        rmse = outcome["run"].check_rmse_m
    return {"used": res.problem.model,
            "candidates": [{"name": res.problem.model, "significant_params": sorted(set(sig)),
                            "check_rmse_m": rmse}]}


def block_report(block, outcome, *, title="jaxcal block report", extra=None) -> dict:
    """report.json for one adjusted block (module docstring). outcome: adjust_block's dict."""
    run = outcome["run"]
    est = outcome.get("estimation")
    res = run.result
    s = res.summary
    p = res.problem
    prep = block.prep
    n_tie = prep.num_tie_obs
    tie_rms, tie_rms0, per_img_n, per_img_rms, track = _tie_statistics(p, prep)
    intr, intr_sig, intr_rows, corr = _intrinsic_tables(block, res)
    rmse = run.check_rmse_m
    if outcome.get("loo_rmse") is not None and not any(r["role"] == "check" for r in run.control):
        rmse = outcome["loo_rmse"]
    cam = _camera_model_section(outcome, res)
    warnings = _report_warnings(block, outcome, cam, intr_rows)
    shares = _cost_shares(block, res)
    explain = _rms_explanation(res, shares, tie_rms0, tie_rms)
    pos = _camera_positions(block, run, p)
    if pos is not None and any(r["role"] == "gcp" for r in run.control) and abs(pos["mean_m"][2]) > 1.0:
        warnings.append(f"the adjusted camera positions sit {abs(pos['mean_m'][2]):.2f} m "
                        f"{'above' if pos['mean_m'][2] > 0 else 'below'} their GNSS heights on average: a "
                        f"vertical datum offset between the GNSS and the GCP heights (geoid undulation, "
                        f"antenna height); correct the GNSS heights or give them a Z sigma that covers it")
    rep = {
        "images_total": int(block.images_total),
        "images_registered": int(p.num_images),
        "num_points": int(prep.num_tie_points),
        "num_observations": int(n_tie),
        "rms_px": tie_rms,
        "crs": block.crs,
        "intrinsics": intr,
        "intrinsics_sigma": intr_sig,
        "control": _control_rows(run, est),
        "check_rmse_m": rmse,
        "variance_components": [c.to_json() for c in est.components] if est is not None else [],
        "gcp_accuracy": getattr(block, "gcp_accuracy", None),
        "snooping": (None if est is None else
                     {"enabled": est.snooping, "alpha": est.alpha,
                      "critical_w": est.critical,
                      "rejections": [r.to_json() for r in est.rejections]}),
        "camera_model": cam,
        "lm_steps_per_solve": list(est.steps) if est is not None else [int(s.iterations)],
        "check_rmse_source": ("leave-one-out" if rmse is outcome.get("loo_rmse") else
                              "check points" if any(r["role"] == "check" for r in run.control) else "none"),
        "leave_one_out": outcome.get("loo_rows") or None,
        "leave_one_out_rmse_m": outcome.get("loo_rmse"),
        "datum": run.datum,
        "model": p.model,
        "rms_px_initial": tie_rms0,
        "sigma0": s.sigma0,
        "iterations": int(s.iterations),
        "termination": s.termination,
        "termination_message": s.termination_message,
        "rms_explanation": explain,
        "cost_shares": shares,
        "observations_per_image": {"mean": float(per_img_n.mean()), "min": int(per_img_n.min()),
                                   "max": int(per_img_n.max())},
        "mean_track_length": float(track[track > 0].mean()) if np.any(track > 0) else 0.0,
        "per_image": _per_image_rows(p, res, per_img_rms, per_img_n),
        "intrinsics_table": intr_rows,
        "correlation": {str(c): {"names": v[0], "matrix": v[1].tolist()} for c, v in corr.items()},
        "camera_positions": pos,
        "control_diagnosis": None if block.diagnosis is None else block.diagnosis.to_json(),
        "marker_sigma_px": prep.marker_sigma_px,
        "warnings": warnings,
        "times_s": outcome.get("times", {}),
        "title": title,
    }
    if extra:
        rep.update(extra)
    return to_json(rep)


def _per_image_rows(p, res, rms, num_obs) -> list[dict]:
    """report.json's per-image rows: name, tie RMS (px), observations, and from the posterior
    covariance the sigma of the projection centre along the block frame's axes (m) and of the
    rotation about the camera's axes (deg); null where there is no covariance or the pose is
    held."""
    sig = res.pose_sigmas()
    rows = []
    for i, (n, r, k) in enumerate(zip(p.image_names, rms, num_obs)):
        row = {"name": n, "rms_px": float(r), "num_obs": int(k),
               "sigma_position_m": None, "sigma_rotation_deg": None}
        if sig is not None and np.all(np.isfinite(sig[0][i])):
            row["sigma_position_m"] = sig[0][i].tolist()
            row["sigma_rotation_deg"] = sig[1][i].tolist()
        rows.append(row)
    return rows


def _pose_precision_lines(rep: dict, figures: dict) -> list[str]:
    """report.md's camera-precision section: the posterior sigmas of the projection centres
    (median and largest per axis, with the image), when the solve had a covariance."""
    rows = [r for r in rep["per_image"] if r.get("sigma_position_m") is not None]
    if not rows:
        return []
    sig = np.array([r["sigma_position_m"] for r in rows])
    rot = np.array([r["sigma_rotation_deg"] for r in rows])
    worst = int(np.argmax(sig[:, 2]))
    L = ["## Camera precision", "",
         f"Posterior sigma of the {len(rows)} estimated projection centres (block frame): median "
         f"X {np.median(sig[:, 0]):.4f}, Y {np.median(sig[:, 1]):.4f}, Z {np.median(sig[:, 2]):.4f} m; "
         f"largest Z sigma {sig[worst, 2]:.4f} m at {rows[worst]['name']}. Rotation sigma about the "
         f"camera axes: median {np.median(rot):.4f} deg.", ""]
    if "pose_precision" in figures:
        L += [f"![camera precision]({figures['pose_precision']})", ""]
    return L


def _tie_statistics(p, prep):
    """Tie-point reprojection figures of the adjusted problem `p` (its first
    `prep.num_tie_obs` observations are the tie points): (RMS px, RMS px of the model as read,
    observations per image, RMS px per image, track length per tie point)."""
    from ..ba.result import project_all

    n_tie = prep.num_tie_obs
    uv, valid = project_all(p)
    e = uv - np.asarray(p.obs_pixels)
    tie = np.arange(p.num_observations) < n_tie
    tie_rms = float(np.sqrt(np.mean(np.sum(e[tie] ** 2, axis=1))))
    uv0, _ = project_all(prep.initial)
    e0 = uv0[:n_tie] - np.asarray(prep.initial.obs_pixels)[:n_tie]
    tie_rms0 = float(np.sqrt(np.mean(np.sum(e0 ** 2, axis=1))))
    obs_img = np.asarray(p.obs_image)[:n_tie]
    per_img_n = np.bincount(obs_img, minlength=p.num_images)
    per_img_rms = np.sqrt(np.bincount(obs_img, weights=np.sum(e[tie] ** 2, axis=1), minlength=p.num_images)
                          / np.maximum(per_img_n, 1))
    track = np.bincount(np.asarray(p.obs_point)[:n_tie], minlength=prep.num_tie_points)
    return tie_rms, tie_rms0, per_img_n, per_img_rms, track


def _report_warnings(block, outcome, cam: dict, intr_rows: list) -> list:
    """The report's warnings: the control diagnosis, the workflow's and the estimation's notes,
    the camera-model choice, non-convergence, and intrinsics far from their initial or EXIF
    values. Adds the EXIF focal length to the focal rows of `intr_rows` (as "exif_prior", px)."""
    run = outcome["run"]
    est = outcome.get("estimation")
    res = run.result
    s = res.summary
    warnings = (list(block.diagnosis.warnings if block.diagnosis else []) + list(block.notes)
                + list(run.notes) + list(est.notes if est is not None else []))
    if est is not None:
        warnings += [f"data snooping rejected the {r.reason}" for r in est.rejections]
        if est.accuracy == "estimate":  # the diagnosis spoke of the file's sigma
            cut = " while their sigma is "
            warnings = [w.split(cut)[0] + ": the file's sigmas are not realistic; the GCP "
                        "coordinate sigmas were estimated from the data instead (see the "
                        "accuracies above)" if cut in w and w.startswith("the GCPs' rays fit")
                        else w for w in warnings]
    warnings += list(cam.get("warnings") or [])
    if s.termination != "converged":
        warnings.append(f"the adjustment did not converge: {s.termination} ({s.termination_message})")
    for r in outcome.get("loo_rows") or []:
        if r.get("termination") != "converged":
            warnings.append(f"leave-one-out without {r['name']} did not converge ({r.get('termination')}); "
                            f"its check figure is where the solver stopped")
    for g in res.intrinsics_report or []:
        warnings.extend(f"camera {g['camera']}: {w}" for w in g["warnings"])
    for r in intr_rows:
        if r["percent"] is not None and abs(r["percent"]) > FAR_PERCENT and r["sigma"] is not None:
            warnings.append(f"{r['name']} moved {r['percent']:+.1f} % from its initial value "
                            f"({r['initial']:.6g} -> {r['adjusted']:.6g} +- {r['sigma']:.2g}, "
                            f"{r['sigmas_from_initial']:.1f} sigma)")
    ex = getattr(block, "exif_prior", None)
    if ex and ex.get("focal_px"):
        for r in intr_rows:
            if r["name"].split("[")[0] in ("f", "fx", "fy"):
                pct = 100 * (r["adjusted"] - ex["focal_px"]) / ex["focal_px"]
                r["exif_prior"] = ex["focal_px"]
                if abs(pct) > FAR_PERCENT:
                    z = (f", {abs(r['adjusted'] - ex['focal_px']) / r['sigma']:.0f} sigma"
                         if r["sigma"] else "")
                    warnings.append(f"{r['name']} moved from the EXIF prior {ex['focal_px']:.1f} px to "
                                    f"{r['adjusted']:.1f} px ({pct:+.1f} %{z}): the EXIF focal length "
                                    f"or sensor size is nominal, or the block cannot separate f from "
                                    f"the heights (see the correlations)")
    return warnings


def _rms_explanation(res, shares: dict, tie_rms0: float, tie_rms: float) -> str | None:
    """Why the tie-point RMS (px) rose in the adjustment, or None when it did not (by > 1 %):
    the control terms' share of the final cost `shares`, or the robust cost being minimised."""
    s = res.summary
    explain = None
    if tie_rms > tie_rms0 * 1.01:
        tot = sum(shares.values())
        pri = tot - shares["tie_reprojection"]
        head = f"The tie-point RMS rose from {tie_rms0:.3f} px (the model as read) to {tie_rms:.3f} px"
        if pri > 0.05 * tot:
            explain = (f"{head}: the control terms pull the block away from the tie-point-only optimum; "
                       f"they hold {100 * pri / tot:.1f} % of the final cost ("
                       + ", ".join(f"{k.replace('_', ' ')} {100 * v / tot:.1f} %" for k, v in shares.items()
                                   if k != "tie_reprojection") + ").")
        elif s.termination == "converged":
            explain = (f"{head}, although the control terms hold only {100 * pri / tot:.1f} % of the final "
                       f"cost: the adjustment minimises the robust ({res._plan.options.loss if res._plan else 'robust'}) "
                       f"cost, which down-weights "
                       f"large residuals, not the plain RMS, and it refines intrinsics the model as read "
                       f"may have held; its cost fell from {s.initial_cost:.6g} to {s.final_cost:.6g}.")
    return explain


def _camera_positions(block, run, p) -> dict | None:
    """Adjusted projection centres against their GNSS position priors (mean and RMSE per axis,
    m), or None when the problem has no position priors."""
    if p.position_prior_xyz is None:
        return None
    from ..ba.gauge import projection_centres

    c = projection_centres(p.quat_wxyz, p.translation)
    ok = np.all(np.isfinite(p.position_prior_sigma), 1)
    d = c - p.position_prior_xyz
    if not ok.any():
        return None
    dd = d[ok]
    gcps = any(r["role"] == "gcp" for r in run.control)
    return dict(images=int(ok.sum()), mean_m=dd.mean(0).tolist(),
                rmse_m=np.sqrt(np.mean(dd ** 2, axis=0)).tolist(),
                note=(block.positions or {}).get("height_note") if gcps else
                "the positions are the only datum, so their mean residual is zero by construction")


def _f(v, fmt="{:.3f}"):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def _accuracy_lines(rep: dict) -> list:
    """The report's first lines: the datum used and the estimated accuracies, each from the
    numbers in report.json."""
    L = [f"**Datum:** {rep['datum']}.", ""]
    vc = rep.get("variance_components") or []
    if vc:
        L += ["**Accuracies** (variance components; a group whose redundancy is too small, or "
              "held by --gcp-accuracy file, keeps its a-priori sigma):", "",
              "| observation group | sigma a priori | sigma estimated | redundancy | estimated |",
              "|---|---|---|---|---|"]
        for c in vc:
            unit = ("px" if c["group"] in ("tie", "marker") else
                    "" if c["group"] == "intrinsic_prior" else "m")
            L.append(f"| {c['group']} | {c['sigma_prior']:.3g} {unit} | "
                     f"{c['sigma_estimated']:.3g} {unit} | {c['redundancy']:.1f} | "
                     f"{'yes' if c['determined'] else 'no: ' + (c.get('note') or '')} |")
        L.append("")
    sn = rep.get("snooping")
    if sn and sn["enabled"]:
        rej = sn["rejections"]
        L += [f"**Data snooping** (alpha {sn['alpha']:g}): "
              + (f"{len(rej)} blunder{'s' if len(rej) != 1 else ''} rejected: "
                 + "; ".join(r["reason"] for r in rej) + "." if rej else
                 "no marker observation or GCP coordinate beyond its critical value.")
              + (" Critical |w| at the final weights: " + ", ".join(
                  f"{g} {k:.2f}" for g, k in (sn.get("critical_w") or {}).items()) + "."
                 if sn.get("critical_w") else ""), ""]
    elif sn:
        L += ["**Data snooping** off (--no-snooping): the control was not tested for blunders.",
              ""]
    return L


def report_markdown(rep: dict, figures: dict) -> str:
    """report.md from report.json's dict and the figures written ({key: file name})."""
    L = [f"# {rep['title']}", ""]
    L += _accuracy_lines(rep)
    L += ["| quantity | value |", "|---|---|",
          f"| images registered | {rep['images_registered']} of {rep['images_total']} |",
          f"| tie points | {rep['num_points']} |",
          f"| observations | {rep['num_observations']} (per image: mean {rep['observations_per_image']['mean']:.0f}, "
          f"min {rep['observations_per_image']['min']}) |",
          f"| mean track length | {rep['mean_track_length']:.2f} images |",
          f"| reprojection RMS | {rep['rms_px']:.3f} px (as read: {rep['rms_px_initial']:.3f} px) |",
          f"| datum | {rep['datum']} |",
          f"| coordinate system | {rep['crs'] or 'none (local)'} |",
          f"| adjustment | {rep['iterations']} iterations, {rep['termination']} |", ""]
    if rep["rms_explanation"]:
        L += [rep["rms_explanation"], ""]
    if rep["warnings"]:
        L += ["## Warnings", ""] + [f"- {w}" for w in rep["warnings"]] + [""]
    if rep["control"]:
        vm = next((c for c in rep.get("variance_components") or [] if c["group"] == "marker"),
                  None)
        ms = (f"sigma {vm['sigma_estimated']:.2f} px (a priori {vm['sigma_prior']:.2f} px)"
              if vm else f"sigma {rep['marker_sigma_px']:.1f} px")
        L += ["## Ground control and check points", "",
              f"Coordinates: estimated minus surveyed, m. GCP image observations weighted with "
              f"{ms}.", "",
              "| point | status | dX m | dY m | dZ m | reprojection px | images | redundancy | "
              "max w / critical | reason |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in rep["control"]:
            role = r.get("status", r["role"]) + (" (no datum)" if r.get("no_datum") else "")
            rej = r.get("markers_rejected") or []
            reason = r.get("reason") or (f"marker{'s' if len(rej) > 1 else ''} in "
                                         f"{', '.join(rej)} rejected" if rej else "")
            L.append(f"| {r['name']} | {role} | {_f(r['dx_m'], '{:+.3f}')} | {_f(r['dy_m'], '{:+.3f}')} | "
                     f"{_f(r['dz_m'], '{:+.3f}')} | {_f(r['reproj_px'], '{:.1f}')} | {r['n_images']} | "
                     f"{_f(r.get('redundancy'), '{:.2f}')} | {_f(r.get('w_over_critical'), '{:.2f}')} | {reason} |")
        L += ["", "dZ is n/a for points without a surveyed height (2-D control). A rejected "
              "point's residuals come from its remaining rays after the adjustment; it holds "
              "nothing of the block.", ""]
        if rep["leave_one_out"]:
            L += ["Leave-one-out: each GCP in turn a check point, adjusted on the others.", "",
                  "| left out | dX m | dY m | dZ m | reprojection px | datum | adjustment |",
                  "|---|---|---|---|---|---|---|"]
            for r in rep["leave_one_out"]:
                L.append(f"| {r['name']} | {_f(r['dx_m'], '{:+.3f}')} | {_f(r['dy_m'], '{:+.3f}')} | "
                         f"{_f(r['dz_m'], '{:+.3f}')} | {_f(r['reproj_px'], '{:.1f}')} | {r['datum']} | "
                         f"{r.get('termination', '')} |")
            bad = [r["name"] for r in rep["leave_one_out"] if r.get("termination") != "converged"]
            if bad:
                L += ["", f"Not converged: {', '.join(bad)} (their figures are where the solver stopped)."]
            L.append("")
        c = rep["check_rmse_m"]
        if rep["check_rmse_source"] != "none":
            L += [f"Check-point RMSE ({rep['check_rmse_source']}): X {_f(c['x'])} m, Y {_f(c['y'])} m, "
                  f"Z {_f(c['z'])} m.", ""]
        else:
            L += ["No check points: the GCP residuals above show only how well the block fits its own "
                  "control, not its accuracy (use --check NAMES or --check-loo).", ""]
        if "control" in figures:
            L += [f"![control residuals]({figures['control']})", ""]
    L += ["## Camera intrinsics", "",
          "| parameter | initial | adjusted | change % | sigma | change / sigma |", "|---|---|---|---|---|---|"]
    for r in rep["intrinsics_table"]:
        L.append(f"| {r['name']} | {r['initial']:.6g} | {r['adjusted']:.6g} | {_f(r['percent'], '{:+.2f}')} | "
                 f"{_f(r['sigma'], '{:.3g}')} | {_f(r['sigmas_from_initial'], '{:.1f}')} |")
    L.append("")
    if "correlation" in figures:
        L += [f"![intrinsic correlations]({figures['correlation']})", ""]
    if rep["camera_positions"]:
        cp = rep["camera_positions"]
        L += ["## Camera positions against their priors", "",
              f"{cp['images']} images; adjusted minus prior: mean dX {cp['mean_m'][0]:+.3f}, dY "
              f"{cp['mean_m'][1]:+.3f}, dZ {cp['mean_m'][2]:+.3f} m; RMSE {cp['rmse_m'][0]:.3f}, "
              f"{cp['rmse_m'][1]:.3f}, {cp['rmse_m'][2]:.3f} m.", ""]
        if cp.get("note"):
            L += [cp["note"] + ".", ""]
        if "positions" in figures:
            L += [f"![camera position residuals]({figures['positions']})", ""]
    L += _pose_precision_lines(rep, figures)
    L += ["## Residuals", ""]
    for k, alt in (("residual_field", "reprojection residuals over the sensor"),
                   ("per_image", "RMS per image"), ("overlap", "overlap map")):
        if k in figures:
            L += [f"![{alt}]({figures[k]})", ""]
    L += ["Costs at the solution (0.5 x sum of squared weighted residuals): "
          + ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in rep["cost_shares"].items()) + ".", ""]
    return "\n".join(L)


def write_block_figures(block, outcome, rep: dict, out: Path) -> dict:
    """The PNGs of the report in `out`; returns {key: file name}."""
    from ..ba.gauge import projection_centres
    from ..ba.result import project_all
    from ..report import block_plots as bp

    run = outcome["run"]
    p = run.result.problem
    prep = block.prep
    n_tie = prep.num_tie_obs
    figs = {}
    uv, _ = project_all(p)
    obs = np.asarray(p.obs_pixels)[:n_tie]
    w, h = np.asarray(p.camera_sizes)[0] if p.camera_sizes is not None else (obs[:, 0].max(), obs[:, 1].max())
    bp.plot_residual_field(obs, obs - uv[:n_tie], float(w), float(h), out / "residual_field.png")
    figs["residual_field"] = "residual_field.png"
    pi = rep["per_image"]
    bp.plot_per_image_rms([r["name"] for r in pi], np.array([r["rms_px"] for r in pi]),
                          np.array([r["num_obs"] for r in pi]), out / "per_image_rms.png")
    figs["per_image"] = "per_image_rms.png"
    for c, v in rep["correlation"].items():
        if len(v["names"]) >= 2:
            bp.plot_correlation_matrix(v["names"], np.asarray(v["matrix"]), out / "correlation.png")
            figs["correlation"] = "correlation.png"
            break
    pts = np.asarray(p.points)[:prep.num_tie_points]
    track = np.bincount(np.asarray(p.obs_point)[:n_tie], minlength=prep.num_tie_points)
    cams = projection_centres(p.quat_wxyz, p.translation)
    ctrl = rep["control"]
    cxy = np.array([prep.xyz[prep.names.index(r["name"])][:2] for r in ctrl]) if ctrl else None
    bp.plot_overlap_map(pts[:, :2], track, cams[:, :2], out / "overlap.png", control_xy=cxy,
                        control_roles=[r["role"] for r in ctrl] if ctrl else None,
                        control_names=[r["name"] for r in ctrl] if ctrl else None)
    figs["overlap"] = "overlap.png"
    if ctrl and any(r["dz_m"] is not None for r in ctrl):
        bp.plot_control_residuals([r["name"] for r in ctrl], [r.get("status", r["role"]) for r in ctrl], cxy,
                                  np.array([[r["dx_m"], r["dy_m"], r["dz_m"]] for r in ctrl]),
                                  out / "control_residuals.png")
        figs["control"] = "control_residuals.png"
    sig = [r["sigma_position_m"] for r in rep["per_image"]]
    if any(v is not None for v in sig):
        bp.plot_pose_precision(cams[:, :2], np.array([v if v is not None else [np.nan] * 3
                                                      for v in sig]), out / "pose_precision.png")
        figs["pose_precision"] = "pose_precision.png"
    if p.position_prior_xyz is not None:
        ok = np.all(np.isfinite(p.position_prior_sigma), 1)
        if ok.any():
            bp.plot_position_residuals(cams[ok, :2], (cams - p.position_prior_xyz)[ok],
                                       out / "position_residuals.png")
            figs["positions"] = "position_residuals.png"
    return figs
