"""The sweep's summary: per-axis plots (Z RMSE and dome amplitude with Monte Carlo error
bars) and report.md, from the rows of results.csv."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np


def _key(v):
    return str(v)


def axis_stats(rows: list[dict], axis: str, metric: str) -> dict:
    """{scenario: [(value, mean, standard error, n)]} of `metric` for each value of `axis`,
    pooled over the other axes' cells (the standard error is the Monte Carlo one, std/sqrt(n)
    over those rows). Trials whose solve did not converge are left out."""
    rows = [r for r in rows if r["converged"] is True]
    out: dict = {}
    values = []
    for r in rows:
        if _key(r[axis]) not in [_key(v) for v in values]:
            values.append(r[axis])
    for name in dict.fromkeys(r["scenario"] for r in rows):
        pts = []
        for v in values:
            x = np.array([r[metric] for r in rows if r["scenario"] == name and _key(r[axis]) == _key(v)], float)
            x = x[np.isfinite(x)]
            if len(x):
                se = float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")
                pts.append((v, float(x.mean()), se, len(x)))
        out[name] = pts
    return out


def axis_file(axis: str) -> str:
    return f"axis_{re.sub(r'[^A-Za-z0-9_]+', '_', axis)}.png"


def plot_axis(rows: list[dict], axis: str, path: Path) -> None:
    """Two panels: check-point Z RMSE and dome amplitude (mm) against `axis`, one line per
    scenario, error bars = 1 Monte Carlo standard error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, metric, label in ((axs[0], "z_rmse_m", "check-point Z RMSE (mm)"),
                              (axs[1], "dome_amplitude_m", "dome amplitude (mm, > 0 dome)")):
        stats = axis_stats(rows, axis, metric)
        labels = None
        for name, pts in stats.items():
            vals = [p[0] for p in pts]
            numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals)
            x = np.array(vals, float) if numeric else np.arange(len(vals))
            if not numeric:
                labels = [str(v) for v in vals]
            ax.errorbar(x, [1000 * p[1] for p in pts], yerr=[1000 * np.nan_to_num(p[2]) for p in pts],
                        marker="o", capsize=3, label=name)
        if labels is not None:
            ax.set_xticks(np.arange(len(labels)), labels)
        if metric == "dome_amplitude_m":
            ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel(axis)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    fig.suptitle(f"{axis}: mean over trials and the other axes, error bars 1 Monte Carlo s.e.")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_summary(out: Path, cfg, rows: list[dict], state: dict) -> dict:
    """axis_<key>.png per swept axis and report.md; returns {axis: file}."""
    from .._fileio import atomic_write_text

    files = {}
    if rows:
        for axis in cfg.axis_names:
            files[axis] = axis_file(axis)
            plot_axis(rows, axis, out / files[axis])
    lines = [f"# Sweep: {cfg.title}", "",
             f"Config `{cfg.path}` (hash {cfg.config_hash}): {len(cfg.cells)} cells x "
             f"{len(cfg.scenario_names)} scenarios x {cfg.trials} trials; {state['tasks_total']} tasks "
             f"({state['tasks_done']} done, {state['tasks_failed']} failed, {state['resumed_tasks']} "
             f"resumed from an earlier run), {state['rows']} rows, {state['wall_s']:.1f} s wall "
             f"({state['mode']}).", ""]
    if state["tasks_failed"]:
        lines += ["**Failed tasks** (rerun the same command to retry them):", ""]
        lines += [f"- `{k}`: {v}" for k, v in state["failures"].items()] + [""]
    lines += ["## Cells", "",
              "Mean over the converged trials +- Monte Carlo standard error (std / sqrt(n)); Z RMSE "
              "and dome amplitude on the check points, in mm. Trials whose solve did not converge "
              "are in results.csv (converged = false) but in no mean or plot.", "",
              "| scenario | " + " | ".join(cfg.axis_names) + " | trials | Z RMSE | dome | converged |",
              "|" + "---|" * (len(cfg.axis_names) + 5)]
    for cell in cfg.cells:
        for name in cfg.scenario_names:
            every = [r for r in rows if r["cell"] == cell.index and r["scenario"] == name]
            sel = [r for r in every if r["converged"] is True]  # a failed solve is no sample
            if not every:
                continue
            if not sel:
                lines.append(f"| {name} | " + " | ".join(str(v) for _, v in cell.values)
                             + f" | {len(every)} | - | - | 0/{len(every)} |")
                continue

            def ms(metric):
                x = np.array([r[metric] for r in sel], float)
                se = x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")
                return f"{1000 * x.mean():.1f} +- {1000 * se:.1f}" if len(x) > 1 else f"{1000 * x.mean():.1f}"

            lines.append(f"| {name} | " + " | ".join(str(v) for _, v in cell.values)
                         + f" | {len(every)} | {ms('z_rmse_m')} | {ms('dome_amplitude_m')} | {len(sel)}/{len(every)} |")
    lines.append("")
    if files:
        lines += ["## Against each axis", ""]
        lines += [f"![{a}]({f})" for a, f in files.items()] + [""]
    lines += ["Columns of results.csv: one row per trial (scenario, cell, trial, every swept axis by "
              "its dotted key, z_rmse_m, xy_rmse_m, dome_amplitude_m, z_mean_m, converged, rms_px, "
              "iterations, termination, task_id, time_s = the task's wall time per trial).", ""]
    atomic_write_text(out / "report.md", "\n".join(lines))
    return files
