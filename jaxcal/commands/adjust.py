"""`jaxcal adjust PROBLEM --out DIR`: bundle-adjust a BAL file (or a COLMAP model folder).

Writes DIR/report.json (costs in the Ceres convention, 0.5 * sum of squared weighted
residuals, px^2; RMS in px; iterations; termination; compile and solve time; sizes; the
solver's full report), the adjusted problem in the input's format (DIR/adjusted.txt for BAL,
DIR/adjusted/ for COLMAP) and DIR/summary.txt. Progress per iteration goes to the terminal.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from ._common import CLIError, atomic_write_json, atomic_write_text, prepare_out_dir

LOSS_CHOICES = ("trivial", "huber", "cauchy", "soft_l1")


def register(sub) -> None:
    p = sub.add_parser(
        "adjust",
        help="bundle-adjust a BAL problem (.txt/.txt.bz2) or a COLMAP model folder",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("problem", metavar="PROBLEM", help="BAL file (.txt or .txt.bz2) or COLMAP sparse model folder")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must be new or empty)")
    p.add_argument("--max-iterations", type=_positive_int, default=100, metavar="N",
                   help="maximum LM iterations (default 100)")
    p.add_argument("--loss", choices=LOSS_CHOICES, default="trivial", help="robust loss (default trivial)")
    p.add_argument("--loss-scale", type=_positive_float, default=1.0, metavar="PX",
                   help="robust loss scale in pixels (default 1)")
    p.add_argument("--linear-solver", choices=("auto", "cholesky", "pcg"), default="auto",
                   help="reduced camera system: dense Cholesky, Schur-Jacobi PCG, or auto (default)")
    p.add_argument("--overwrite", action="store_true", help="replace the contents of an existing --out")
    p.add_argument("--calibration", metavar="calib.json",
                   help="jaxcal calibration.json (from `jaxcal calibrate`) for the problem's cameras")
    p.add_argument("--calibration-mode", choices=("fixed", "prior"), default=None,
                   help="hold the calibration's intrinsics fixed, or use them as a prior (mean, sigma, correlation)")
    p.add_argument("--points-behind", choices=("drop", "error", "keep"), default="drop",
                   help="BAL points behind all their cameras at the start: drop them (default, reported), "
                        "refuse the file, or keep them")
    p.add_argument("--no-covariance", action="store_true", help="skip posterior intrinsic covariance")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    p.set_defaults(func=run)


def _positive_int(s: str) -> int:
    import argparse

    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}")
    return v


def _positive_float(s: str) -> float:
    import argparse

    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {s!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {s!r}")
    return v


# ----------------------------------------------------------------------------- input types


def input_kind(path: Path) -> str:
    """"bal" for .txt/.txt.bz2/.bz2 files, "colmap" for folders; CLIError otherwise."""
    if not path.exists():
        raise CLIError(f"PROBLEM {path} does not exist; give a BAL file (.txt, .txt.bz2) or a COLMAP model folder.")
    if path.is_dir():
        return "colmap"
    name = path.name.lower()
    if name.endswith((".txt", ".txt.bz2", ".bz2")):
        return "bal"
    raise CLIError(f"PROBLEM {path}: unknown input type (suffix {path.suffix!r}); expected a BAL file "
                   f"(.txt or .txt.bz2) or a COLMAP sparse model folder (cameras/images/points3D).")


def read_problem(path: Path, kind: str, points_behind: str = "drop"):
    """(problem, notes) from PROBLEM by input kind; reader errors become one-line CLIErrors."""
    from ..io import FormatError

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
        try:
            from ..io.colmap import read_colmap
        except ImportError:
            raise CLIError(f"PROBLEM {path} is a folder (a COLMAP model?) but this jaxcal has no COLMAP "
                           f"reader (jaxcal.io.colmap.read_colmap); give a BAL file instead.") from None
        return read_colmap(path), notes
    except FormatError as e:
        raise CLIError(str(e)) from None
    except (FileNotFoundError, ValueError) as e:
        raise CLIError(f"PROBLEM {path}: {e}") from None


def write_problem(problem, out: Path, kind: str) -> Path:
    """The adjusted problem in the input's format: DIR/adjusted.txt (BAL) or DIR/adjusted/ (COLMAP)."""
    if kind == "bal":
        from ..io.bal import write_bal

        write_bal(out / "adjusted.txt", problem)
        return out / "adjusted.txt"
    from ..io.colmap import write_colmap

    return write_colmap(problem, out / "adjusted")


# ----------------------------------------------------------------------------- calibration


def load_calibration(path: str | Path) -> dict:
    """A jaxcal calibration.json: dict with model, width, height, params/sigma (name -> value),
    optional covariance (p x p, model order) or correlation, pixel_origin (default "opencv")."""
    path = Path(path)
    try:
        calib = json.loads(path.read_text())
    except FileNotFoundError:
        raise CLIError(f"--calibration {path} does not exist.") from None
    except json.JSONDecodeError as e:
        raise CLIError(f"--calibration {path}:{e.lineno}: not valid JSON ({e.msg}).") from None
    if not isinstance(calib, dict):
        raise CLIError(f"--calibration {path}: expected a JSON object with keys model, width, height, params, sigma.")
    missing = [k for k in ("model", "params") if k not in calib]
    if missing:
        raise CLIError(f"--calibration {path}: missing key(s) {missing}; expected model, width, height, params, sigma.")
    from ..camera import get_model

    try:
        model = get_model(calib["model"])
    except ValueError as e:
        raise CLIError(f"--calibration {path}: {e}") from None
    params = calib["params"]
    if not isinstance(params, dict) or set(params) != set(model.param_names):
        got = sorted(params) if isinstance(params, dict) else type(params).__name__
        raise CLIError(f"--calibration {path}: 'params' must map every {model.name} parameter "
                       f"{list(model.param_names)} to a value, got {got}.")
    calib["_path"] = str(path)
    return calib


def _calibration_arrays(calib: dict):
    """(mean (p,), cov (p, p), sigma (p,)) in model order; sigma 0 / missing = held fixed."""
    import numpy as np

    from ..camera import get_model

    model = get_model(calib["model"])
    names = model.param_names
    mean = np.array([float(calib["params"][n]) for n in names])
    sig_in = calib.get("sigma") or {}
    sigma = np.array([float(sig_in.get(n, 0.0) or 0.0) for n in names])
    if "covariance" in calib and calib["covariance"] is not None:
        cov = np.asarray(calib["covariance"], dtype=np.float64)
    else:
        corr = np.asarray(calib.get("correlation", np.eye(len(names))), dtype=np.float64)
        if corr.shape != (len(names), len(names)):
            corr = np.eye(len(names))
        cov = corr * np.outer(sigma, sigma)
    if cov.shape != (len(names), len(names)) or not np.all(np.isfinite(cov)) or not np.all(np.isfinite(mean)):
        raise CLIError(f"--calibration {calib['_path']}: covariance must be a finite {len(names)}x{len(names)} "
                       f"matrix in the order {list(names)}, got shape {cov.shape}.")
    return mean, cov, sigma


def apply_calibration(problem, calib: dict, mode: str):
    """(problem, refine_intrinsics) with the calibration held fixed or as a prior on every group."""
    import numpy as np

    from ..camera import shift_pixel_origin

    if calib["model"] != problem.model:
        hint = (" BAL files always use the Snavely 'BAL' model (f, k1, k2), so a calibration cannot "
                "apply to them; use it with a COLMAP model whose cameras are "
                f"{calib['model']!r}." if problem.model == "BAL" else
                " Convert the calibration or read the model with matching cameras.")
        raise CLIError(f"--calibration {calib['_path']}: its camera model {calib['model']!r} differs from "
                       f"the problem's model {problem.model!r}.{hint}")
    if problem.camera_sizes is not None and calib.get("width") and calib.get("height"):
        sizes = np.asarray(problem.camera_sizes)
        bad = np.flatnonzero((sizes[:, 0] != calib["width"]) | (sizes[:, 1] != calib["height"]))
        if bad.size:
            c = int(bad[0])
            raise CLIError(f"--calibration {calib['_path']}: calibrated for {calib['width']}x{calib['height']} px "
                           f"but camera {c} is {sizes[c, 0]}x{sizes[c, 1]} px; rescale the calibration first.")
    mean, cov, sigma = _calibration_arrays(calib)
    # calibration.json is in OpenCV's pixel origin unless it says otherwise; COLMAP problems
    # keep COLMAP's (top-left pixel centre at 0.5, 0.5).
    src = calib.get("pixel_origin", "opencv")
    dst = problem.meta.get("pixel_origin", "colmap")
    shift = {("opencv", "colmap"): 0.5, ("colmap", "opencv"): -0.5}.get((src, dst), 0.0)
    mean = shift_pixel_origin(problem.model, mean, shift)
    n_cam = problem.num_cameras
    intr = np.tile(mean, (n_cam, 1))
    if mode == "fixed":
        return problem.replace(intrinsics=intr), ()
    from ..camera import get_model

    free = tuple(n for n, s in zip(get_model(problem.model).param_names, sigma) if s > 0)
    if not free:
        raise CLIError(f"--calibration {calib['_path']}: --calibration-mode prior needs 'sigma' values > 0; "
                       f"use --calibration-mode fixed to hold the intrinsics.")
    keep = sigma > 0
    cov = np.where(np.outer(keep, keep), cov, 0.0)
    return problem.replace(intrinsics=intr, intrinsic_prior_mean=intr.copy(),
                           intrinsic_prior_cov=np.tile(cov, (n_cam, 1, 1))), free


# ----------------------------------------------------------------------------- solve


def choose_gauge(problem):
    """The datum: control (GCPs, position priors) when present, else a free network."""
    from .. import ba

    if problem.gcp_point is not None or problem.position_prior_xyz is not None:
        return ba.Gauge.controlled()
    if hasattr(ba.Gauge, "free"):
        return ba.Gauge.free()  # what Ceres's BAL example does: no gauge, LM damping
    return ba.Gauge.first_pose_and_scale()


def default_refine_intrinsics(problem, kind: str):
    """BAL: everything (Ceres's BAL example refines all 9 camera parameters). COLMAP: all but
    the principal point (as COLMAP's bundle adjuster)."""
    from ..camera import get_model

    if kind == "bal":
        return "all"
    model = get_model(problem.model)
    return tuple(n for n in model.param_names if n not in model.principal_point_names)


def _json_safe(obj):
    """NaN/inf -> None and numpy -> Python, so report.json is strict JSON."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "tolist"):  # jax arrays
        return _json_safe(np.asarray(obj).tolist())
    return obj


def build_report(result, problem, *, path, kind, refine_intrinsics, gauge, options, notes, calib, mode) -> dict:
    """report.json: the Contract keys first, then inputs, then the solver's full report."""
    s = result.summary
    full = result.report() if hasattr(result, "report") else {}
    rep = {
        "initial_cost": float(s.initial_cost),
        "final_cost": float(s.final_cost),
        "rms_px": float(s.rms_px),
        "iterations": int(s.iterations),
        "termination": str(s.termination),
        "termination_message": str(getattr(s, "termination_message", "")),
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
                     "linear_solver": str(getattr(s, "linear_solver", options.linear_solver)),
                     "linear_solver_requested": options.linear_solver,
                     "calibration": None if calib is None else {"path": calib["_path"], "mode": mode}},
        "solver": full,
    }
    return _json_safe(rep)


def run(args) -> int:
    from ..report.summary import format_summary

    path = Path(args.problem)
    out = Path(args.out)
    # refuse early, before a long read/solve
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not args.overwrite)):
        prepare_out_dir(out, args.overwrite)
    if (args.calibration is None) != (args.calibration_mode is None):
        raise CLIError("--calibration and --calibration-mode fixed|prior go together; give both or neither.")
    kind = input_kind(path)
    calib = load_calibration(args.calibration) if args.calibration else None
    t0 = time.perf_counter()
    problem, notes = read_problem(path, kind, args.points_behind)
    read_s = time.perf_counter() - t0
    refine_intrinsics = default_refine_intrinsics(problem, kind)
    if calib is not None:
        problem, refine_intrinsics = apply_calibration(problem, calib, args.calibration_mode)
    try:
        problem.validate()
    except ValueError as e:
        raise CLIError(f"PROBLEM {path}: {e}") from None
    for note in notes:
        print(f"jaxcal adjust: note: {note}", file=sys.stderr)
    print(f"jaxcal adjust: {path}: {problem.num_images} images, {problem.num_cameras} intrinsic groups "
          f"({problem.model}), {problem.num_points} points, {problem.num_observations} observations "
          f"(read in {read_s:.2f} s)", flush=True)

    from .. import ba

    gauge = choose_gauge(problem)
    refine = ba.Refine(intrinsics=refine_intrinsics)
    try:
        options = ba.SolveOptions(loss=args.loss, loss_scale_px=args.loss_scale, max_steps=args.max_iterations,
                                  linear_solver=args.linear_solver, covariance=not args.no_covariance,
                                  verbose=not args.quiet)
    except ValueError as e:
        raise CLIError(str(e)) from None
    if not hasattr(ba, "solve"):
        raise CLIError("this jaxcal has no solver yet (jaxcal.ba.solve); nothing was written.")
    try:
        result = ba.solve(problem, refine=refine, gauge=gauge, options=options, throw=False)
    except ValueError as e:  # datum / rank / option problems named by the solver
        raise CLIError(f"cannot adjust {path}: {e}") from None

    out = prepare_out_dir(out, args.overwrite)
    report = build_report(result, problem, path=path, kind=kind, refine_intrinsics=refine_intrinsics,
                          gauge=gauge, options=options, notes=notes, calib=calib, mode=args.calibration_mode)
    adjusted = write_problem(result.problem, out, kind)
    atomic_write_json(out / "report.json", report)
    full = result.summary.full() if hasattr(result.summary, "full") else ""
    atomic_write_text(out / "summary.txt", format_summary(report, full))
    brief = result.summary.brief() if hasattr(result.summary, "brief") else report["termination"]
    print(brief)
    print(f"wrote {out / 'report.json'}, {adjusted}, {out / 'summary.txt'}")
    if report["termination"] in ("diverged", "nonfinite", "failed"):
        print(f"jaxcal adjust: error: solve ended {report['termination']}: {report['termination_message']}",
              file=sys.stderr)
        return 1
    return 0
