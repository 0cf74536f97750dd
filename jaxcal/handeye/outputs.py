"""What `jaxcal handeye` writes: handeye.json (the contract keys and the full result),
report.md (a readable summary) and residuals.png (rotation / translation loop residuals and the
reprojection RMS per station)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def write_handeye(folder, result) -> list[Path]:
    """Write handeye.json, report.md, residuals.png for a HandEyeResult into `folder`."""
    folder = Path(folder)
    d = result.to_dict()
    paths = [folder / "handeye.json", folder / "report.md", folder / "residuals.png"]
    paths[0].write_text(json.dumps(d, indent=2) + "\n")
    paths[1].write_text(report_markdown(result, d))
    plot_residuals(result, paths[2])
    return paths


def _fmt_vec(v, scale=1.0, digits=4) -> str:
    return "(" + ", ".join(f"{x * scale:.{digits}g}" for x in np.asarray(v)) + ")"


def report_markdown(result, d=None) -> str:
    d = d or result.to_dict()
    xn, yn = result.frame_names
    s = result.sigma
    lines = [f"# Hand-eye calibration ({d['mode'].replace('_', ' ')})", "",
             f"- adjustment: {'converged' if result.converged else 'NOT CONVERGED'}: {result.summary.brief()}",
             f"- stations used: {len(result.stations_used)}; flagged: "
             f"{', '.join(d['stations_flagged']) or 'none'}; unused: "
             + (", ".join(f"{k} ({v})" for k, v in result.unused.items()) or "none"),
             f"- reprojection RMS {result.rms_px:.4f} px; sigma0 {result.sigma0 if result.sigma0 is None else f'{result.sigma0:.4f}'}"
             f" (corner sigma {result.corner_sigma_px:.4g} px, robot sigma {result.robot_sigma[0]:.4g} deg / "
             f"{result.robot_sigma[1] * 1000:.4g} mm)",
             f"- start: {result.start} (closed forms, reprojection RMS px: "
             + ", ".join(f"{f.method} {f.rms_px:.4g}" for f in result.closed_forms) + ")", "",
             "| transform | quat_wxyz | translation (m) | sigma rotation (deg) | sigma translation (mm) |",
             "| --- | --- | --- | --- | --- |"]
    for name, q, t, sl in ((xn, result.x_quat_wxyz, result.x_translation, slice(0, 6)),
                           (yn, result.y_quat_wxyz, result.y_translation, slice(6, 12))):
        ss = s[sl]
        lines.append(f"| {name} | {_fmt_vec(q, digits=8)} | {_fmt_vec(t, digits=6)} | "
                     f"{_fmt_vec(np.degrees(ss[:3]))} | {_fmt_vec(ss[3:], 1000)} |")
    lines += ["", "Rotation sigmas are about the axes of the frame each transform maps into "
              "(left increments); scaled by sigma0^2.", "",
              "| station | corners | RMS (px) | rotation residual (deg) | translation residual (mm) | "
              "loop chi2 (6 dof) | flagged | used |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for st in result.stations:
        lines.append(f"| {st.name} | {st.num_corners} | {st.rms_px:.4f} | {st.rotation_residual_deg:.5f} | "
                     f"{st.translation_residual_m * 1000:.4f} | {st.loop_chi2:.2f} | "
                     f"{'yes' if st.flagged else ''} | {'yes' if st.used else 'no'} |")
    lines += ["", "Flagged: loop chi-square above chi2(6).ppf(0.9973) = 20.1 in units of the robot "
              "sigma, or corner chi-square above its 3-sigma level.", ""]
    return "\n".join(lines)


def plot_residuals(result, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st = result.stations
    x = np.arange(len(st))
    colors = ["tab:red" if s.flagged else "tab:blue" for s in st]
    fig, axes = plt.subplots(3, 1, figsize=(max(6, 0.45 * len(st) + 2), 8), sharex=True)
    rows = ((axes[0], [s.rotation_residual_deg for s in st], "rotation residual (deg)",
             result.robot_sigma[0]),
            (axes[1], [s.translation_residual_m * 1000 for s in st], "translation residual (mm)",
             result.robot_sigma[1] * 1000),
            (axes[2], [s.rms_px for s in st], "reprojection RMS (px)", None))
    for ax, vals, label, sigma in rows:
        ax.bar(x, vals, color=colors)
        ax.set_ylabel(label)
        if sigma is not None:
            ax.axhline(np.sqrt(3) * sigma, color="k", ls="--", lw=1,
                       label="expected norm of the robot noise (sqrt(3) sigma)")
            ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title("loop residual per station: implied vs measured robot pose (red: flagged)")
    axes[2].set_xticks(x)
    axes[2].set_xticklabels([s.name for s in st], rotation=60, ha="right", fontsize=7)
    axes[2].set_xlabel("station (image)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_handeye(out_dir, robot_poses, corners, calibration, **kw):
    """`calibrate_handeye(...)` then `write_handeye(out_dir, ...)`; returns the result (never
    raises on non-convergence: the files say so, `result.converged` is False)."""
    from .adjust import calibrate_handeye

    result = calibrate_handeye(robot_poses, corners, calibration, throw=False, **kw)
    write_handeye(out_dir, result)
    return result
