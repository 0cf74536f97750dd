"""Adjust a problem file (BAL or COLMAP model) and write the results: what `jaxcal adjust` runs.

`adjust_file(path, out_dir, ...)` reads the problem (`input_kind`, `read_problem`), optionally
applies a calibration.json (`jaxcal.io.calibration`), picks the datum (`choose_gauge`) and the
refined intrinsics (`default_refine_intrinsics`), solves with `jaxcal.ba.solve`, and writes
out_dir/report.json (`build_report`: costs in the Ceres convention, 0.5 * sum of squared
weighted residuals, px^2; RMS in px; iterations; termination; compile and solve time; sizes;
the solver's full report), the adjusted problem in the input's format (out_dir/adjusted.txt
for BAL, out_dir/adjusted/ for COLMAP) and out_dir/summary.txt.

Errors about the input or the options are ValueErrors of one line naming the file (a
`jaxcal.io.FormatError` for malformed files).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

from .._fileio import OutputFolder, atomic_write_json, atomic_write_npy, atomic_write_text
from .._json import to_json
from ..io import FormatError
from ..io.calibration import apply_calibration, load_calibration

def input_kind(path: Path) -> str:
    """"bal" for .txt/.txt.bz2/.bz2 files, "colmap" for folders; ValueError otherwise."""
    if not path.exists():
        raise ValueError(f"PROBLEM {path} does not exist; give a BAL file (.txt, .txt.bz2) or a COLMAP model folder.")
    if path.is_dir():
        return "colmap"
    name = path.name.lower()
    if name.endswith((".txt", ".txt.bz2", ".bz2")):
        return "bal"
    raise ValueError(f"PROBLEM {path}: unknown input type (suffix {path.suffix!r}); expected a BAL file "
                     f"(.txt or .txt.bz2) or a COLMAP sparse model folder (cameras/images/points3D).")


def read_problem(path: Path, kind: str, points_behind: str = "drop"):
    """(problem, notes) from a BAL file or COLMAP folder (`kind` from `input_kind`); notes are
    one-line remarks on what the reader changed (points dropped)."""
    notes = []
    try:
        if kind == "bal":
            from ..io.bal import read_bal

            problem = read_bal(path, points_behind=points_behind)
            dropped = problem.meta.get("dropped_points")
            if dropped is not None and len(dropped):
                notes.append(f"dropped {len(dropped)} points behind all their cameras at the start "
                             f"({problem.meta['dropped_observations']} observations); "
                             f"--points-behind keep|error to change")
            return problem, notes
        from ..io.colmap import read_colmap

        return read_colmap(path), notes
    except FormatError:
        raise
    except (FileNotFoundError, ValueError) as e:
        raise ValueError(f"PROBLEM {path}: {e}") from None


def write_problem(problem, out: Path, kind: str) -> Path:
    """The adjusted problem in the input's format: out/adjusted.txt (BAL) or out/adjusted/ (COLMAP)."""
    if kind == "bal":
        from ..io.bal import write_bal

        write_bal(out / "adjusted.txt", problem)
        return out / "adjusted.txt"
    from ..io.colmap import write_colmap

    return write_colmap(problem, out / "adjusted")


def choose_gauge(problem):
    """The datum: control (GCPs, position priors) when present, else a free network (no gauge,
    LM damping: what Ceres's BAL example does)."""
    from .. import ba

    if problem.gcp_point is not None or problem.position_prior_xyz is not None:
        return ba.Gauge.controlled()
    return ba.Gauge.free()


def default_refine_intrinsics(problem, kind: str):
    """BAL: everything (Ceres's BAL example refines all 9 camera parameters). COLMAP: all but
    the principal point (as COLMAP's bundle adjuster)."""
    from ..camera import get_model

    if kind == "bal":
        return "all"
    model = get_model(problem.model)
    return tuple(n for n in model.param_names if n not in model.principal_point_names)


FAR_POINT_FACTOR = 1000.0  # a point this many times farther out than the median point is flagged


def weak_points(points, factor: float = FAR_POINT_FACTOR) -> dict | None:
    """Adjusted points far outside the block (distance from the median point > `factor` x the
    median distance): nearly parallel rays leave them weakly determined. None when there are none;
    else dict(count, max_distance, median_distance, indices (first 20))."""
    import numpy as np

    X = np.asarray(points, np.float64)
    if not len(X):
        return None
    d = np.linalg.norm(X - np.median(X, axis=0), axis=1)
    med = float(np.median(d))
    far = np.flatnonzero(d > factor * max(med, 1e-12))
    if not far.size:
        return None
    return {"count": int(far.size), "max_distance": float(d[far].max()), "median_distance": med,
            "indices": far[:20].tolist()}


def build_report(result, problem, *, path, kind, refine_intrinsics, gauge, options, notes, calib, mode) -> dict:
    """report.json: the Contract keys first, then inputs, then the solver's full report."""
    s = result.summary
    weak = weak_points(result.problem.points)
    if weak is not None:
        notes = list(notes) + [
            f"{weak['count']} adjusted points lie more than {FAR_POINT_FACTOR:g}x farther from the block's "
            f"median point than the median point does (up to {weak['max_distance']:.3g} vs "
            f"{weak['median_distance']:.3g}): weakly determined (nearly parallel rays); their "
            f"coordinates are not meaningful (report.json weak_points)"]
    rep = {
        "initial_cost": float(s.initial_cost),
        "final_cost": float(s.final_cost),
        "rms_px": float(s.rms_px),
        "iterations": int(s.iterations),
        "termination": str(s.termination),
        "termination_message": str(s.termination_message),
        "compile_time_s": float(s.compile_time_s),
        "solve_time_s": float(s.solve_time_s),
        "num_cameras": problem.num_cameras,
        "num_images": problem.num_images,
        "num_points": problem.num_points,
        "num_observations": problem.num_observations,
        "cost_convention": "0.5 * sum of squared weighted residuals (px^2), incl. prior terms",
        "input": {"path": str(path), "format": kind, "model": problem.model, "notes": notes},
        "settings": {"refine_intrinsics": refine_intrinsics, "gauge": gauge.kind, "loss": options.loss,
                     "loss_scale_px": options.loss_scale_px, "max_iterations": options.max_steps,
                     "linear_solver": str(s.linear_solver),
                     "linear_solver_requested": options.linear_solver,
                     "calibration": None if calib is None else {"path": calib["_path"], "mode": mode}},
        "weak_points": weak,
        "rig": _rig_report(result),
        "solver": {**result.report(), "linear_solver_estimates": _estimates(result)},
    }
    return to_json(rep)


def _estimates(result) -> dict:
    """{linear-solver path: predicted seconds per LM step} of the plan (solver_cost)."""
    plan = getattr(result, "plan", None)
    return {k: float(v) for k, v in (getattr(plan, "linear_solver_estimates", None) or {}).items()}


def _rig_report(result) -> dict | None:
    """A rig problem's adjusted sensor_from_rig per sensor (quat w, x, y, z; translation in
    the problem's units) and, with a covariance, the posterior sigmas of the refined ones
    (rotation: of the left increment, deg; translation per axis)."""
    import numpy as np

    problem = result.problem
    rig = problem.rig
    if rig is None:
        return None
    sensors = problem.meta.get("colmap", {}).get("rig_sensors") or [
        (None, None)] * rig.num_sensors
    sig = {}
    try:
        cc = result.camera_covariance()
    except ValueError:  # solved without a covariance
        cc = None
    if cc is not None:
        d = np.sqrt(np.maximum(np.diag(cc["cov"]), 0.0))
        sig = {lab: float(v) for lab, v in zip(cc["labels"], d)}
    out = []
    for s, (r, c) in enumerate(sensors):
        e = {"rig_id": r, "camera_id": c, "reference": bool(rig.sensor_is_ref[s]),
             "refined": bool(rig.sensor_free[s]),
             "sensor_from_rig": {"quat_wxyz": rig.sensor_quat_wxyz[s].tolist(),
                                 "translation_m": rig.sensor_translation[s].tolist()}}
        if f"sensor{s}.wx" in sig:
            e["sigma_rotation_deg"] = [float(np.degrees(sig[f"sensor{s}.w{a}"])) for a in "xyz"]
            e["sigma_translation_m"] = [sig[f"sensor{s}.t{a}"] for a in "xyz"]
        out.append(e)
    return {"num_frames": rig.num_frames, "num_sensors": rig.num_sensors, "sensors": out}


@dataclasses.dataclass(frozen=True)
class AdjustOutcome:
    """What `adjust_file` produced: the solver's BundleResult, the report.json dict and the
    files written (report, adjusted, summary)."""

    result: object
    report: dict
    report_path: Path
    adjusted_path: Path
    summary_path: Path


#: LM iterations of `adjust_file` when none are asked for
MAX_STEPS = 100


def adjust_file(path, out_dir, *, max_steps: int | None = None, loss: str | None = "trivial",
                loss_scale_px: float = 1.0,
                linear_solver: str = "auto", calibration=None, calibration_mode: str | None = None,
                points_behind: str = "drop", covariance: bool = True, verbose: bool = True,
                overwrite: bool = False, log: Callable[[str], None] | None = None,
                note: Callable[[str], None] | None = None,
                point_covariance: bool = False) -> AdjustOutcome:
    """Read, adjust and write one problem (see the module docstring).

    Args:
        path: BAL file (.txt, .txt.bz2) or COLMAP sparse model folder.
        out_dir: output folder; checked first (a file, a non-empty folder without `overwrite`
            or an unwritable place is refused before any work), built aside after the solve and
            swapped in whole (`jaxcal._fileio.OutputFolder`): an old folder is replaced, never
            merged, and a failed or interrupted run leaves it as it was.
        max_steps, loss, loss_scale_px, linear_solver, covariance, verbose: `ba.SolveOptions`
            (max_steps None: `MAX_STEPS`).
        calibration, calibration_mode: a calibration.json path and "fixed" | "prior" (both or
            neither), applied to every intrinsic group.
        points_behind: BAL points behind all their cameras at the start: "drop", "error", "keep".
        log: receives the problem's size line before the solve; note: each reader note.
        point_covariance: also write point_sigmas.npy (n_points, 3): every point's posterior
            sigma along X, Y, Z (m; NaN for held or inestimable points), beside report.json.
    Returns:
        AdjustOutcome. Raises ValueError (one line) for bad input, options or datum.
    """
    from .. import ba
    from ..report.summary import format_summary

    if (calibration is None) != (calibration_mode is None) or calibration_mode not in (None, "fixed", "prior"):
        raise ValueError(f"adjust_file(calibration=..., calibration_mode=...) go together, mode 'fixed' or "
                         f"'prior'; got calibration={calibration!r}, calibration_mode={calibration_mode!r}.")
    log = log or (lambda msg: None)
    note = note or (lambda msg: None)
    path, out = Path(path), Path(out_dir)
    folder = OutputFolder(out, overwrite)
    folder.check()  # before a long read and solve
    kind = input_kind(path)
    calib = load_calibration(calibration) if calibration is not None else None
    t0 = time.perf_counter()
    problem, notes = read_problem(path, kind, points_behind)
    read_s = time.perf_counter() - t0
    refine_intrinsics = default_refine_intrinsics(problem, kind)
    if calib is not None:
        problem, refine_intrinsics = apply_calibration(problem, calib, calibration_mode)
    try:
        problem.validate()
    except ValueError as e:
        raise ValueError(f"PROBLEM {path}: {e}") from None
    for n in notes:
        note(n)
    log(f"{path}: {problem.num_images} images, {problem.num_cameras} intrinsic groups "
        f"({problem.model}), {problem.num_points} points, {problem.num_observations} observations "
        f"(read in {read_s:.2f} s)")

    gauge = choose_gauge(problem)
    refine = ba.Refine(intrinsics=refine_intrinsics)
    options = ba.SolveOptions(loss=loss or "trivial", loss_scale_px=loss_scale_px,
                              max_steps=MAX_STEPS if max_steps is None else max_steps,
                              linear_solver=linear_solver, covariance=covariance, verbose=verbose)
    if point_covariance and not covariance:
        raise ValueError("point sigmas need the posterior covariance: leave covariance on "
                         "(no --no-covariance) with --point-covariance.")
    try:
        plan = ba.analyze(problem, refine, gauge, options)
    except ValueError as e:  # datum / rank / option problems named by the solver
        raise ValueError(f"cannot adjust {path}: {e}") from None
    if verbose:
        log("compiling the solver (cached after the first run) ...")
    try:
        result = ba.solve(problem, plan=plan, throw=False)
    except ValueError as e:
        raise ValueError(f"cannot adjust {path}: {e}") from None
    if result.summary.covariance_warning:
        log(f"warning: {result.summary.covariance_warning}")

    report = build_report(result, problem, path=path, kind=kind, refine_intrinsics=refine_intrinsics,
                          gauge=gauge, options=options, notes=notes, calib=calib, mode=calibration_mode)
    with folder as tmp:
        adjusted = write_problem(result.problem, tmp, kind)
        atomic_write_json(tmp / "report.json", report)
        if point_covariance and result.covariance is not None:  # else: the warning says why
            atomic_write_npy(tmp / "point_sigmas.npy", result.point_sigmas())
        atomic_write_text(tmp / "summary.txt", format_summary(report, result.summary.full()))
    return AdjustOutcome(result, report, out / "report.json", out / adjusted.relative_to(tmp),
                         out / "summary.txt")
