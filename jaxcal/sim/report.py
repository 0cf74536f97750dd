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
    plots.plot_dome_heatmaps([{"name": r.metrics["name"], "check_xyz": r.block.check_xyz,
                               "dz": r.check_errors[:, 2], "dome_amplitude_m": r.metrics["dome_amplitude_m"]}
                              for r in res], out / PLOTS["dome_heatmap"])
    files["dome_heatmap"] = PLOTS["dome_heatmap"]
    sc = rep["scenarios"]
    if sc:
        plots.plot_rmse_bars([s["name"] for s in sc], [s["z_rmse_m"] for s in sc], [s["xy_rmse_m"] for s in sc],
                             out / PLOTS["checkpoint_rmse"], z_sigma_m=[s.get("z_sigma_posterior_m") for s in sc])
        files["checkpoint_rmse"] = PLOTS["checkpoint_rmse"]
        plots.plot_intrinsics_table([s["name"] for s in sc], [s["intrinsics_error"] for s in sc],
                                    out / PLOTS["intrinsics_error"])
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


def key_results(rep: dict) -> list[str]:
    """Plain-language comparisons for the scenarios present (by their demo names)."""
    sc = {s["name"]: s for s in rep["scenarios"]}
    out = []

    def both(a, b, what):
        if a in sc and b in sc:
            A, B = sc[a], sc[b]
            za, zb = A.get("z_sigma_posterior_m"), B.get("z_sigma_posterior_m")
            exp = (f"expected (posterior) {_mm(za)} vs {_mm(zb)} mm, ratio {za / zb:.1f}; "
                   if za and zb else "")
            out.append(f"- {what}: check-point Z RMSE {_mm(A['z_rmse_m'])} mm vs {_mm(B['z_rmse_m'])} mm "
                       f"(ratio {A['z_rmse_m'] / B['z_rmse_m']:.1f}; {exp}`{a}` vs `{b}`).")

    both("nadir_selfcal", "selfcal_obliques", "Obliques vs nadir-only self-calibration")
    both("nadir_selfcal", "selfcal_rtk", "RTK camera positions vs weak control")
    both("nadir_selfcal", "selfcal_cross_strips", "Cross strips vs none (same height: little help)")
    both("nadir_selfcal", "precal_fixed", "A good pre-calibration held fixed vs nadir self-calibration")
    both("nadir_selfcal", "precal_prior", "Pre-calibration as a prior vs nadir self-calibration")
    if "precal_fixed_f_drift" in sc and "selfcal_obliques" in sc:
        A, B = sc["precal_fixed_f_drift"], sc["selfcal_obliques"]
        out.append(f"- Pre-calibration with f off by 0.4 % held fixed, weak control: Z RMSE {_mm(A['z_rmse_m'])} mm "
                   f"(mean Z {_mm(A['z_mean_m'])} mm; the error goes into the camera heights) vs self-cal + "
                   f"obliques {_mm(B['z_rmse_m'])} mm.")
    if "precal_fixed_f_drift_rtk" in sc and "selfcal_obliques_rtk" in sc:
        A, B = sc["precal_fixed_f_drift_rtk"], sc["selfcal_obliques_rtk"]
        out.append(f"- With RTK positions the same drifted pre-calibration shifts the terrain: Z RMSE "
                   f"{_mm(A['z_rmse_m'])} mm (mean {_mm(A['z_mean_m'])} mm) vs self-cal + obliques + RTK "
                   f"{_mm(B['z_rmse_m'])} mm (ratio {A['z_rmse_m'] / B['z_rmse_m']:.0f}).")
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
    if rep["dome_law"]:
        dev = max(abs(e["measured_m"] / e["predicted_m"] - 1) for e in rep["dome_law"])
        out.append(f"- Dome law dk1 D^2/(4H): measured amplitudes within {100 * dev:.1f} % of the prediction, "
                   f"dome for dk1 > 0 (k1 over-estimated), bowl for dk1 < 0.")
    return out


def markdown(rep: dict, files: dict) -> str:
    """The Markdown report text."""
    L = [f"# {rep['title']}", "", rep.get("description", ""), ""]
    n_tr = max([s.get("monte_carlo", {}).get("trials", 1) for s in rep["scenarios"]] or [1])
    L += ["## Scenarios", "",
          f"Z/XY RMSE are realised check-point errors ({n_tr} noise draw(s) per scenario, pooled); "
          "'Z sigma' is the solver's posterior sigma of check-point heights, i.e. the expected Z RMSE. "
          "With few draws the realised ranking of two scenarios can flip by chance; the expected one "
          "cannot. dome: centre-to-edge height error of the fitted paraboloid, + = dome, - = bowl.", "",
          "| scenario | images (obl.) | Z RMSE mm | XY RMSE mm | mean Z mm | dome mm | dome % H | "
          "Z sigma mm | corr f-k1 | corr k1-k2 | rms px |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in rep["scenarios"]:
        L.append(f"| {s['name']} | {s['num_images']} ({s['num_oblique']}) | {_mm(s['z_rmse_m'])} | "
                 f"{_mm(s['xy_rmse_m'])} | {_mm(s['z_mean_m'])} | {_mm(s['dome_amplitude_m'], '{:+.1f}')} "
                 f"({s['dome_shape']}) | {_f(s['dome_percent_of_height'], '{:+.4f}')} | "
                 f"{_mm(s.get('z_sigma_posterior_m'))} | {_f(s['corr_f_k1'])} | {_f(s['corr_k1_k2'])} | "
                 f"{_f(s['rms_px'])} |")
    L += ["", "Descriptions:", ""] + [f"- **{s['name']}**: {s['description']}" for s in rep["scenarios"]]
    mc = [s for s in rep["scenarios"] if "monte_carlo" in s]
    if mc:
        L += ["", "Monte Carlo (Z RMSE pooled over trials; scatter = std of each check point's Z error "
                  "over trials, RMS over points, vs the solver's posterior sigma):", "",
              "| scenario | trials | Z RMSE mean +- std mm | dome mean +- std mm | Z scatter mm | Z sigma mm |",
              "|---|---|---|---|---|---|"]
        for s in mc:
            m = s["monte_carlo"]
            L.append(f"| {s['name']} | {m['trials']} | {_mm(m['z_rmse_m']['mean'])} +- {_mm(m['z_rmse_m']['std'])} | "
                     f"{_mm(m['dome_amplitude_m']['mean'], '{:+.1f}')} +- {_mm(m['dome_amplitude_m']['std'])} | "
                     f"{_mm(m.get('z_scatter_m'))} | {_mm(s.get('z_sigma_posterior_m'))} |")
    if rep["dome_law"]:
        L += ["", "## Dome law", "",
              "k1 held fixed at k1_true + dk1 (forward convention, normalised coordinates), corner GCPs: "
              "the fitted centre-to-edge amplitude against dk1 D^2 / (4 H).", "",
              "| dk1 | D m | H m | predicted mm | measured mm | measured / predicted |", "|---|---|---|---|---|---|"]
        for e in rep["dome_law"]:
            L.append(f"| {e['dk1']:+g} | {e['width_m']:g} | {e['height_m']:g} | {_mm(e['predicted_m'], '{:+.1f}')} | "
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
