"""The human-readable report (Markdown with PNGs) and report.json of a simulation suite,
plus the simulated block's exports (COLMAP model, GCP/check-point file, truth)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .block import draw_noise, make_problem

PLOTS = {
    "flight_plan": "flight_plan.png",
    "dome_heatmap": "dome_heatmap.png",
    "checkpoint_rmse": "checkpoint_rmse.png",
    "intrinsics_error": "intrinsics_error.png",
    "dome_law": "dome_law.png",
}


def _mm(v, fmt="{:.1f}"):
    return "-" if v is None else fmt.format(1000 * v)


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def write_plots(out: Path, suite_out: dict) -> dict:
    """All PNGs of the suite into `out`; returns {key: file name}."""
    from ..report import plots

    rep = suite_out["report"]
    res = suite_out["results"] + suite_out["dome_results"]
    files = {}
    plots.plot_flight_plans(suite_out["blocks"], out / PLOTS["flight_plan"])
    files["flight_plan"] = PLOTS["flight_plan"]
    law_names = {r.metrics["name"] for r in suite_out["dome_results"]}
    plots.plot_dome_heatmaps([{"name": r.metrics["name"], "check_xyz": r.block.check_xyz,
                               "dz": r.check_errors[:, 2], "dome_amplitude_m": r.metrics["dome_amplitude_m"],
                               "dome_amplitude_se_m": r.metrics.get("dome_amplitude_se_m"),
                               "dome_shape": r.metrics["dome_shape"], "draws": r.metrics.get("dome_draws", 1),
                               "group": "dome law (k1 held wrong)" if r.metrics["name"] in law_names
                               else "scenarios"}
                              for r in res], out / PLOTS["dome_heatmap"])
    files["dome_heatmap"] = PLOTS["dome_heatmap"]
    sc = rep["scenarios"]
    if sc:
        def mc_std(s, k):
            m = s.get("monte_carlo")
            return m[k]["std"] if m else None

        plots.plot_rmse_bars([s["name"] for s in sc], [s["z_rmse_m"] for s in sc], [s["xy_rmse_m"] for s in sc],
                             out / PLOTS["checkpoint_rmse"], z_sigma_m=[s.get("z_sigma_posterior_m") for s in sc],
                             z_std_m=[mc_std(s, "z_rmse_m") for s in sc],
                             xy_std_m=[mc_std(s, "xy_rmse_m") for s in sc])
        files["checkpoint_rmse"] = PLOTS["checkpoint_rmse"]
        plots.plot_intrinsics_errors([s["name"] for s in sc], [s["intrinsics_error"] for s in sc],
                                     out / PLOTS["intrinsics_error"],
                                     sigmas=[s.get("intrinsics_sigma") or {} for s in sc])
        files["intrinsics_error"] = PLOTS["intrinsics_error"]
    if rep["dome_law"]:
        plots.plot_dome_law(rep["dome_law"], out / PLOTS["dome_law"])
        files["dome_law"] = PLOTS["dome_law"]
    return files


def export_block(out: Path, block, problem) -> dict:
    """The simulated block: COLMAP text model (true poses and points, noisy observations) via
    jaxcal.io.colmap, a GCP/check-point file in jaxcal's text format, and truth.json."""
    files = {}
    try:
        from ..io.colmap import write_colmap

        write_colmap(problem, out / "block_colmap", format="txt")
        files["colmap_model"] = "block_colmap"
    except Exception as e:  # the model may not be a COLMAP one (e.g. METASHAPE_FRAME)
        files["colmap_model_error"] = f"{type(e).__name__}: {e}"
    lines = ["# name  X  Y  Z  sigma_xy  sigma_z  [gcp|check]   (local metres, truth)"]
    for k, (n, p) in enumerate(zip(block.gcp_names, block.gcp_xyz)):
        lines.append(f"{n} {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} 0.01 0.02")
    for k, p in enumerate(block.check_xyz):
        lines.append(f"CHK{k + 1} {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} 0.01 0.02 check")
    lines.append("# name  image  u  v   (noisy observations, COLMAP pixel origin)")
    for g, pi in enumerate(block.gcp_point):
        sel = np.flatnonzero(problem.obs_point == pi)
        for o in sel:
            u, v = problem.obs_pixels[o]
            lines.append(f"{block.gcp_names[g]} {problem.image_names[problem.obs_image[o]]} {u:.3f} {v:.3f}")
    for o in range(len(problem.check_obs_image)):
        u, v = problem.check_obs_pixels[o]
        lines.append(f"CHK{problem.check_obs_point[o] + 1} {problem.image_names[problem.check_obs_image[o]]} "
                     f"{u:.3f} {v:.3f}")
    from .._fileio import atomic_write_json, atomic_write_text

    atomic_write_text(out / "control_points.txt", "\n".join(lines) + "\n")
    files["control_points"] = "control_points.txt"
    atomic_write_json(out / "truth.json", {
        "model": block.model, "intrinsics": block.intrinsics, "image_names": problem.image_names,
        "image_group": block.image_group, "centers": block.centers, "quat_wxyz": block.quat_wxyz,
        "translation": block.translation, "gcp_xyz": block.gcp_xyz, "check_xyz": block.check_xyz,
        "summary": block.summary()})
    files["truth"] = "truth.json"
    return files


CLEAR_RATIO = 1.5
"""Two Z errors differ clearly when their ratio is at least this (either way)."""

LAW_TOLERANCE = 0.15
"""The dome law holds when every measured amplitude is within 15 % of dk1 D^2 / (4 H)."""

MIN_IMAGES = 6
"""Fewer images than this make no block: its figures are reported, its comparisons are not."""

LAW_SIGMAS = 3.0
"""A dome-law check needs the predicted amplitude above 3 posterior check-point Z sigmas."""


def _category(ratio: float) -> int:
    """+1: the alternative is clearly more accurate, -1: clearly less, 0: no clear difference."""
    return 1 if ratio >= CLEAR_RATIO else -1 if ratio <= 1 / CLEAR_RATIO else 0


def _verdict(ratio: float, b: str) -> str:
    c = _category(ratio)
    if c > 0:
        return f"`{b}` {ratio:.1f} times more accurate"
    if c < 0:
        return f"`{b}` {1 / ratio:.1f} times less accurate"
    return f"no clear difference (ratio within {CLEAR_RATIO:g}x either way)"


def block_warnings(s: dict) -> list[str]:
    """Why scenario metrics `s` come from a degenerate block ([] when they do not): too few
    images, an adjustment that did not finish, or (dome-law scenarios) a predicted dome
    below `LAW_SIGMAS` posterior check-point height sigmas, i.e. not measurable there."""
    from ..report.metrics import predicted_dome_m

    w = []
    name = s.get("name", "?")
    if s.get("num_images", MIN_IMAGES) < MIN_IMAGES:
        w.append(f"`{name}` has {s['num_images']} images (fewer than {MIN_IMAGES}: not a block)")
    rms = s.get("rms_px")
    if rms is not None and not np.isfinite(rms):
        w.append(f"`{name}`: the adjustment did not finish (rms {rms})")
    zs = s.get("z_sigma_posterior_m")
    if s.get("calibration") == "dk1_fixed" and s.get("dk1") and zs is not None:
        pred = abs(predicted_dome_m(s["dk1"], s["width_m"], s["height_m"]))
        if not pred > LAW_SIGMAS * zs:
            w.append(f"`{name}`: the dome law predicts {1000 * pred:.1f} mm at H = {s['height_m']:g} m, under "
                     f"{LAW_SIGMAS:g} posterior check-point Z sigmas ({1000 * zs:.0f} mm each): not measurable "
                     "on this block")
    return w


def dome_text(s: dict) -> str:
    """'+12.3 +- 4.5 mm (dome)', '+1.2 +- 4.5 mm (not significant)' or '+12.3 mm (dome, 1 draw)'."""
    amp, se = s["dome_amplitude_m"], s.get("dome_amplitude_se_m")
    if se is None:
        return f"{_mm(amp, '{:+.1f}')} mm ({s['dome_shape']}, 1 draw)"
    return f"{_mm(amp, '{:+.1f}')} +- {_mm(se)} mm ({s['dome_shape']})"


def _comparison(A: dict, B: dict, a: str, b: str, what: str) -> str:
    """One comparison of Z RMSE; its verdict comes from the expected (posterior) ratio when
    both have one (free of the luck of the noise draws), else from the realised ratio."""
    ra = A["z_rmse_m"] / B["z_rmse_m"]
    za, zb = A.get("z_sigma_posterior_m"), B.get("z_sigma_posterior_m")
    n = min(A.get("monte_carlo", {}).get("trials", 1), B.get("monte_carlo", {}).get("trials", 1))
    draws = f"{n} noise draw{'s' if n > 1 else ''}"
    text = (f"- {what}: check-point Z RMSE {_mm(A['z_rmse_m'])} mm vs {_mm(B['z_rmse_m'])} mm "
            f"(ratio {ra:.1f}, {draws}")
    if za and zb:
        rx = za / zb
        text += f"; expected (posterior) {_mm(za)} vs {_mm(zb)} mm, ratio {rx:.1f}): {_verdict(rx, b)} as expected"
        if _category(ra) == _category(rx):
            text += ", and the realised errors agree"
        else:
            text += f", while the realised errors show {_verdict(ra, b)} (chance of {draws})"
    else:
        text += f"): realised, {_verdict(ra, b)}"
    return text + f" (`{a}` vs `{b}`)."


def _drift(A: dict, B: dict, a: str, b: str, control: str) -> str:
    """A pre-calibration with a focal error held fixed: does the height error go into the
    camera heights (small mean Z) or into the terrain (mean Z near H df/f)?"""
    fe = A.get("precal_focal_error") or 0.0
    shift = A["height_m"] * fe
    zm = A["z_mean_m"]
    if shift and abs(zm) < 0.25 * abs(shift):
        where = (f"mean Z {_mm(zm)} mm, under a quarter of the {_mm(abs(shift))} mm a block with fixed "
                 "camera heights would show: the camera heights absorb the error")
    elif shift and abs(zm) >= 0.5 * abs(shift):
        where = (f"mean Z {_mm(zm)} mm, at least half of the {_mm(abs(shift))} mm H df/f: the error shifts "
                 "the terrain")
    else:
        where = f"mean Z {_mm(zm)} mm (H df/f = {_mm(abs(shift))} mm: partly absorbed by the camera heights)"
    r = A["z_rmse_m"] / B["z_rmse_m"]
    return (f"- Pre-calibration with f off by {100 * fe:.1f} % held fixed, {control}: Z RMSE {_mm(A['z_rmse_m'])} mm "
            f"({where}) vs {_mm(B['z_rmse_m'])} mm for `{b}` (ratio {r:.1f}: {_verdict(r, b)}).")


def _law_clause(law: list) -> str:
    dev = max(abs(e["measured_m"] / e["predicted_m"] - 1) for e in law)
    if dev <= LAW_TOLERANCE:
        text = f"measured amplitudes agree with the prediction within {100 * dev:.1f} %"
    else:
        worst = max(law, key=lambda e: abs(e["measured_m"] / e["predicted_m"] - 1))
        text = (f"measured amplitudes deviate from the prediction by up to {100 * dev:.0f} % "
                f"(`{worst.get('name', '?')}`, over the {100 * LAW_TOLERANCE:g} % tolerance: the law does not "
                "describe this block)")
    follows = [np.sign(e["measured_m"]) == np.sign(e["dk1"]) for e in law]
    if all(follows):
        parts = []
        if any(e["dk1"] > 0 for e in law):
            parts.append("a dome for every dk1 > 0 (k1 over-estimated)")
        if any(e["dk1"] < 0 for e in law):
            parts.append("a bowl for every dk1 < 0")
        text += "; " + " and ".join(parts)
    else:
        bad = [e for e, ok in zip(law, follows) if not ok]
        text += "; the sign does not follow dk1 for " + ", ".join(
            f"`{e.get('name', '?')}` (dk1 {e['dk1']:+g}: {'dome' if e['measured_m'] > 0 else 'bowl'})" for e in bad)
    return text


def _dome_law_text(law: list) -> str:
    """One clause per geometry (the law is for near-vertical imaging; obliques may break it)."""
    groups: dict = {}
    for e in law:
        groups.setdefault(e.get("geometry") or f"D={e['width_m']:g} m, H={e['height_m']:g} m", []).append(e)
    if len(groups) == 1:
        return f"- Dome law dk1 D^2/(4H): {_law_clause(law)}."
    return "- Dome law dk1 D^2/(4H): " + "; ".join(f"{g}: {_law_clause(es)}" for g, es in groups.items()) + "."


def degenerate_warnings(rep: dict) -> list[str]:
    """Block warnings of every scenario and dome-law scenario of the report."""
    return [w for s in rep["scenarios"] + rep.get("dome_law_scenarios", []) for w in block_warnings(s)]


def key_results(rep: dict) -> list[str]:
    """Plain-language comparisons for the scenarios present (by their demo names). Every
    sentence states only what its numbers meet; scenarios on degenerate blocks are left out
    of the comparisons (`degenerate_warnings` says why)."""
    bad = {s["name"] for s in rep["scenarios"] + rep.get("dome_law_scenarios", []) if block_warnings(s)}
    sc = {s["name"]: s for s in rep["scenarios"] if s["name"] not in bad}
    out = []

    def both(a, b, what):
        if a in sc and b in sc:
            out.append(_comparison(sc[a], sc[b], a, b, what))

    both("nadir_selfcal", "selfcal_obliques", "Obliques vs nadir-only self-calibration")
    both("nadir_selfcal", "selfcal_rtk", "RTK camera positions vs weak control")
    both("nadir_selfcal", "selfcal_cross_strips", "Cross strips (same height) vs none")
    both("nadir_selfcal", "precal_fixed", "A good pre-calibration held fixed vs nadir self-calibration")
    both("nadir_selfcal", "precal_prior", "Pre-calibration as a prior vs nadir self-calibration")
    if "precal_fixed_f_drift" in sc and "selfcal_obliques" in sc:
        out.append(_drift(sc["precal_fixed_f_drift"], sc["selfcal_obliques"], "precal_fixed_f_drift",
                          "selfcal_obliques", "weak control"))
    if "precal_fixed_f_drift_rtk" in sc and "selfcal_obliques_rtk" in sc:
        out.append(_drift(sc["precal_fixed_f_drift_rtk"], sc["selfcal_obliques_rtk"], "precal_fixed_f_drift_rtk",
                          "selfcal_obliques_rtk", "RTK positions"))
    both("nadir_selfcal_gcp_only", "selfcal_obliques", "Corner GCPs only (no GNSS) vs obliques")
    for n in ("nadir_selfcal", "nadir_selfcal_gcp_only", "selfcal_obliques"):
        if n in sc and sc[n].get("corr_f_k1") is not None:
            s = sc[n]
            sig = s["intrinsics_sigma"]
            sf = next((v for k, v in sig.items() if k in ("f", "fx")), None)
            weak = (f" f is nearly undetermined (sigma {sf:.0f} px): the network is close to singular, so "
                    "its posterior sigmas are linearised guesses, not reliable accuracies."
                    if sf is not None and sf > 100 else "")
            out.append(f"- Posterior correlations, `{n}`: f-k1 {s['corr_f_k1']:+.2f}, k1-k2 {s['corr_k1_k2']:+.2f}, "
                       f"k2-k3 {_f(s.get('corr_k2_k3'), '{:+.2f}')}; sigma k1 {sig.get('k1', float('nan')):.1e}.{weak}")
    law = [e for e in rep["dome_law"] if e.get("name") not in bad and e.get("predicted_m")]
    if law:
        out.append(_dome_law_text(law))
    return out


def markdown(rep: dict, files: dict) -> str:
    """The Markdown report text."""
    L = [f"# {rep['title']}", "", rep.get("description", ""), ""]
    n_tr = max([s.get("monte_carlo", {}).get("trials", 1) for s in rep["scenarios"]] or [1])
    warn = rep.get("warnings") or degenerate_warnings(rep)
    if warn:
        L += ["## Warnings", "", "Degenerate blocks: their figures are listed, but they take no part in the key "
              "results or findings.", ""] + [f"- {w}" for w in warn] + [""]
    L += ["## Scenarios", "",
          f"Z/XY RMSE are realised check-point errors ({n_tr} noise draw(s) per scenario, pooled); "
          "'Z sigma' is the solver's posterior sigma of check-point heights, i.e. the expected Z RMSE. "
          "With few draws the realised ranking of two scenarios can flip by chance; the expected one "
          "cannot. dome: centre-to-edge height error of the fitted paraboloid, + = dome, - = bowl; with "
          "several draws the mean over the draws +- its standard error, 'not significant' when within two "
          "standard errors of zero; mean Z is also the mean over the draws.", "",
          "| scenario | images (obl.) | Z RMSE mm | XY RMSE mm | mean Z mm | dome mm | dome % H | "
          "Z sigma mm | corr f-k1 | corr k1-k2 | rms px |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in rep["scenarios"]:
        L.append(f"| {s['name']} | {s['num_images']} ({s['num_oblique']}) | {_mm(s['z_rmse_m'])} | "
                 f"{_mm(s['xy_rmse_m'])} | {_mm(s['z_mean_m'])} | {dome_text(s)} "
                 f"| {_f(s['dome_percent_of_height'], '{:+.4f}')} | "
                 f"{_mm(s.get('z_sigma_posterior_m'))} | {_f(s['corr_f_k1'])} | {_f(s['corr_k1_k2'])} | "
                 f"{_f(s['rms_px'])} |")
    L += ["", "Descriptions:", ""] + [f"- **{s['name']}**: {s['description']}" for s in rep["scenarios"]]
    mc = [s for s in rep["scenarios"] if "monte_carlo" in s]
    if mc:
        L += ["", "Monte Carlo (Z RMSE pooled over trials; scatter = std of each check point's Z error "
                  "over trials, RMS over points, vs the solver's posterior sigma):", "",
              "| scenario | trials | Z RMSE mean +- std mm | dome mean +- std mm | dome mean +- std. error mm | "
              "Z scatter mm | Z sigma mm |",
              "|---|---|---|---|---|---|---|"]
        for s in mc:
            m = s["monte_carlo"]
            L.append(f"| {s['name']} | {m['trials']} | {_mm(m['z_rmse_m']['mean'])} +- {_mm(m['z_rmse_m']['std'])} | "
                     f"{_mm(m['dome_amplitude_m']['mean'], '{:+.1f}')} +- {_mm(m['dome_amplitude_m']['std'])} | "
                     f"{dome_text(s)} | {_mm(m.get('z_scatter_m'))} | {_mm(s.get('z_sigma_posterior_m'))} |")
    if rep["dome_law"]:
        L += ["", "## Dome law", "",
              "k1 held fixed at k1_true + dk1 (forward convention, normalised coordinates), each on its "
              "block with its control: the fitted centre-to-edge amplitude against dk1 D^2 / (4 H).", "",
              "| name | geometry | dk1 | D m | H m | predicted mm | measured mm | measured / predicted |",
              "|---|---|---|---|---|---|---|---|"]
        for e in rep["dome_law"]:
            L.append(f"| {e.get('name', '')} | {e.get('geometry', '')} | {e['dk1']:+g} | {e['width_m']:g} | "
                     f"{e['height_m']:g} | {_mm(e['predicted_m'], '{:+.1f}')} | "
                     f"{_mm(e['measured_m'], '{:+.1f}')} | {_f(e['ratio'])} |")
    f = rep.get("findings", {})
    if f:
        L += ["", "## Key results", ""] + key_results(rep)
        L += ["", "All findings (report.json `findings`):", ""]
        L += [f"- `{k}`: {_f(v) if isinstance(v, float) else v}" for k, v in f.items()]
    if rep["scenarios"]:
        params = [p for p in rep["scenarios"][0]["intrinsics_error"]
                  if any(abs(s["intrinsics_error"].get(p, 0)) > 0 for s in rep["scenarios"])]
        L += ["", "## Intrinsics error (estimated - true; focal and principal point in px)", "",
              "| scenario | " + " | ".join(params) + " |", "|---" * (len(params) + 1) + "|"]
        for s in rep["scenarios"]:
            L.append(f"| {s['name']} | " + " | ".join(f"{s['intrinsics_error'][p]:.3g}" for p in params) + " |")
    L += ["", "## Figures", ""]
    for key, title in (("flight_plan", "Flight plans"), ("dome_heatmap", "Check-point Z error per scenario"),
                       ("checkpoint_rmse", "Check-point RMSE"), ("intrinsics_error", "Intrinsics error"),
                       ("dome_law", "Dome law")):
        if key in files:
            L += [f"### {title}", "", f"![{title}]({files[key]})", ""]
    if "colmap_model" in files or "control_points" in files:
        L += ["## Exported block", ""]
        for k in ("colmap_model", "control_points", "truth"):
            if k in files:
                L.append(f"- {k}: `{files[k]}`")
        if "colmap_model_error" in files:
            L.append(f"- COLMAP export skipped: {files['colmap_model_error']}")
    L += ["", "## Conventions", ""] + [f"- `{k}`: {v}" for k, v in rep.get("conventions", {}).items()]
    L += ["", f"Run time {rep.get('time_s', 0):.1f} s.", ""]
    return "\n".join(L)


def write_report(out: str | Path, suite_out: dict, *, export: bool = True) -> dict:
    """report.json, report.md, the PNGs and (export=True) the block exports into `out`."""
    from .._fileio import atomic_write_json, atomic_write_text

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = write_plots(out, suite_out)
    if export and suite_out["results"]:
        r0 = suite_out["results"][0]
        prob = make_problem(r0.block, r0.scenario.noise, draws=draw_noise(r0.block, r0.scenario.noise, [r0.scenario.seed, 0]),
                            perturb_init=False)
        files.update(export_block(out, r0.block, prob))
    rep = dict(suite_out["report"])
    rep["files"] = files
    atomic_write_json(out / "report.json", rep)
    atomic_write_text(out / "report.md", markdown(rep, files))
    return files
