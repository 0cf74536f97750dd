"""Human-readable summary.txt of an adjustment (from the report.json dict of `jaxcal adjust`)."""

from __future__ import annotations


def _g(v, fmt=".6g", unit=""):
    return "n/a" if v is None else f"{v:{fmt}}{unit}"


def _solver_line(name, estimates) -> str:
    """The chosen path, with its predicted time per LM step and the next cheapest one's."""
    if not estimates or name not in estimates:
        return str(name)
    others = sorted((v, k) for k, v in estimates.items() if k != name)
    text = f"{name} (predicted {estimates[name]:.3g} s per step"
    return text + (f"; next {others[0][1]} {others[0][0]:.3g} s)" if others else ")")


def format_summary(report: dict, solver_full: str = "") -> str:
    """A few aligned lines (sizes, costs in px^2, RMS in px, termination, timings, settings),
    then the solver's own full summary text when given."""
    inp, st = report.get("input", {}), report.get("settings", {})
    ic, fc = report.get("initial_cost"), report.get("final_cost")
    decrease = "n/a" if not ic or fc is None else f"{100 * (1 - fc / ic):.4g} %"
    rows = [
        ("input", f"{inp.get('path')} ({inp.get('format')}, model {inp.get('model')})"),
        ("images / cameras", f"{report.get('num_images')} images, {report.get('num_cameras')} intrinsic groups"),
        *([("rig", f"{report['rig']['num_frames']} frames, {report['rig']['num_sensors']} sensors "
                   f"({sum(x['refined'] for x in report['rig']['sensors'])} sensor_from_rig refined)")]
          if report.get("rig") else []),
        ("points / observations", f"{report.get('num_points')} points, {report.get('num_observations')} observations"),
        ("initial cost", f"{_g(ic, '.10g')} px^2  (0.5 * sum of squared weighted residuals)"),
        ("final cost", f"{_g(fc, '.10g')} px^2  (decrease {decrease})"),
        ("RMS reprojection error", _g(report.get("rms_px"), ".4f", " px")),
        ("iterations", str(report.get("iterations"))),
        ("termination", f"{report.get('termination')}  {report.get('termination_message', '')}".rstrip()),
        ("time", f"compile {_g(report.get('compile_time_s'), '.2f', ' s')}, "
                 f"solve {_g(report.get('solve_time_s'), '.2f', ' s')}"),
        ("refined intrinsics", str(st.get("refine_intrinsics"))),
        ("gauge", str(st.get("gauge"))),
        ("loss", f"{st.get('loss')} (scale {st.get('loss_scale_px')} px)"),
        ("linear solver", _solver_line(st.get("linear_solver"),
                                       (report.get("solver") or {}).get("linear_solver_estimates"))),
    ]
    if st.get("calibration"):
        rows.append(("calibration", f"{st['calibration']['path']} ({st['calibration']['mode']})"))
    for note in inp.get("notes") or []:
        rows.append(("note", note))
    width = max(len(k) for k, _ in rows)
    text = "jaxcal adjust summary\n\n" + "\n".join(f"{k:<{width}}  {v}" for k, v in rows) + "\n"
    groups = (report.get("solver") or {}).get("intrinsics") or []
    for g in groups:
        text += f"\nAdjusted intrinsics, group {g.get('camera')} (sigma: posterior, sigma0-scaled)\n"
        for n, v, s in zip(g.get("names", []), g.get("values", []), g.get("sigma", [])):
            text += f"  {n:<8} {_g(v, '.10g')}  +- {_g(s, '.3g')}\n"
        for w in g.get("warnings", []):
            text += f"  warning: {w}\n"
    if solver_full:
        text += "\nSolver report\n\n" + solver_full.rstrip() + "\n"
    return text
