"""BAL benchmark: jaxcal vs Ceres (native, through pycolmap) vs scipy least_squares.

Run:  python -m benchmarks --only bal [--quick]   or   python -m benchmarks.bal [--quick]

Same problems, same cost (BAL/Snavely projection, trivial loss, 0.5 * sum r^2 in px^2), and
comparable stopping (relative cost decrease 1e-6 on an accepted step, at most 100 iterations):
* jaxcal: `jaxcal.ba.solve`, every camera parameter (r, t, f, k1, k2) and point free, no gauge
  constraint when the solver offers `Gauge.free()` (as Ceres's BAL example), covariance off.
* Ceres 2.x through pycolmap's native bundle adjuster (C++ cost and Jacobians): each BAL camera
  becomes a COLMAP RADIAL camera (f, cx = cy = 0 held, k1, k2) in its own rig, with the camera
  frame turned 180 deg about y and the observation x negated (BAL looks down -z; the squared
  residuals are identical). SPARSE_SCHUR, 2 threads, function_tolerance 1e-6, no gauge fixing.
* scipy: `least_squares(method="trf", jac_sparsity=..., x_scale="jac")` with 2-point finite
  differences, the SciPy-cookbook way, ftol 1e-6, max 100 iterations, killed after a time cap.

Each solver runs in its own subprocess; it reports its own peak RSS (VmHWM) and, as a
check independent of every solver's bookkeeping, the final cost recomputed with one numpy
Snavely implementation. Problems: the real Ladybug-49 file (../shared/data/bal; its 10 points
that lie behind all their cameras are dropped for every solver, see `jaxcal.io.read_bal`:
the Snavely formula is blind to P -> -P, but COLMAP's cost zeroes residuals behind the
camera and jaxcal's BAL model marks them invalid, so only the dropped problem has one cost
for all three; its initial cost is 850802.09 px^2 against the cookbook's 850912.46) and
the generated problems of `GENERATED`: the synthetic strips of benchmarks/synthetic_bal.py
(synthetic-50/250/1000), the same under random camera/point labels (unordered-50/1000,
`synthetic_bal.permute_bal`) and the UAV grid blocks of benchmarks/uav_grid.py (uav-grid-100:
5 serpentine strips x 20 nadir images, uav-grid-250: 10 x 25, uav-grid-1000: 25 x 40,
uav-grid-3000: 50 x 60; benchmarks/growth.py runs the last three; uav-<shape>: the other
block shapes of `uav_grid.SHAPES` at about 1000 images, among them a double grid and a grid
with cross strips). Default: Ladybug and every
problem of `FULL`; `--quick`: Ladybug + synthetic-50; `--problems NAME...`: any of them.
Results go to benchmarks/results/bal-<label>.json and a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .synthetic_bal import SIZES, bal_cost, make_named, make_unordered, rodrigues_rotate
from .uav_grid import SHAPES as UAV_SHAPES, make_shape, make_uav_grid

ROOT = Path(__file__).resolve().parents[1]
LADYBUG_CANDIDATES = (ROOT.parent / "shared" / "data" / "bal" / "problem-49-7776-pre.txt.bz2",
                      Path("/work/shared/data/bal/problem-49-7776-pre.txt.bz2"),
                      ROOT / "tests" / "data" / "bal" / "problem-49-7776-pre.txt.bz2")
RESULTS = Path(__file__).resolve().parent / "results"
SOLVERS = ("jaxcal", "ceres", "scipy")
FTOL, MAX_ITERATIONS = 1e-6, 100
ARRAY_KEYS = ("cameras", "points", "camera_index", "point_index", "pixels")
# generated problems: name -> (generator(seed) -> dict with the ARRAY_KEYS, source)
GENERATED = {
    **{name: ((lambda seed, name=name: make_named(name, seed=seed)), "benchmarks/synthetic_bal.py")
       for name in SIZES},
    "unordered-50": (lambda seed: make_unordered(50, seed=seed),
                     "benchmarks/synthetic_bal.py: permute_bal(synthetic-50)"),
    "unordered-1000": (lambda seed: make_unordered(1000, seed=seed),
                       "benchmarks/synthetic_bal.py: permute_bal(synthetic-1000)"),
    "uav-grid-100": (lambda seed: make_uav_grid(5, 20, seed=seed), "benchmarks/uav_grid.py: 5 strips x 20"),
    "uav-grid-250": (lambda seed: make_uav_grid(10, 25, seed=seed), "benchmarks/uav_grid.py: 10 strips x 25"),
    "uav-grid-1000": (lambda seed: make_uav_grid(25, 40, seed=seed), "benchmarks/uav_grid.py: 25 strips x 40"),
    "uav-grid-3000": (lambda seed: make_uav_grid(50, 60, seed=seed), "benchmarks/uav_grid.py: 50 strips x 60"),
    # the other UAV block shapes at full size (uav_grid.SHAPES: about 1000 images each, the
    # corridor 600), 75 points per image as the uav-grid problems
    **{f"uav-{name}": ((lambda seed, spec=full: make_shape(spec, seed=seed)),
                       f"benchmarks/uav_grid.py: SHAPES[{name!r}]")
       for name, (full, _) in UAV_SHAPES.items() if name != "grid-3000"},
}
FULL = ("ladybug-49", *SIZES, "uav-grid-1000", "unordered-1000")  # the default problem set


def _peak_rss_mb() -> float:
    """Peak RSS of this process (MiB). VmHWM, not ru_maxrss: ru_maxrss survives exec, so a
    worker would inherit the driver's peak from before the fork."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _cost(arrays) -> float:
    return bal_cost(*(arrays[k] for k in ARRAY_KEYS))


# ----------------------------------------------------------------------------- workers


def run_jaxcal(arrays: dict, repeats: int, linear_solver: str = "auto") -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.runtime.x64 import cpu_sync_dispatch

    # as the jaxcal CLI runs (jaxcal.runtime.x64.enable_x64_and_cache), unless --async-dispatch
    sync_dispatch = os.environ.get("JAXCAL_BENCH_ASYNC") != "1"
    if sync_dispatch:  # (before the backend starts: nothing has computed yet)
        cpu_sync_dispatch()
    cache = os.environ.get("JAXCAL_BENCH_CACHE")
    if cache:  # persistent compilation cache, to time a second process's (cached) compile
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    import jaxcal.ba as ba
    from jaxcal.io.bal import bal_arrays_from_problem, problem_from_bal_arrays

    problem = problem_from_bal_arrays(*(arrays[k] for k in ARRAY_KEYS))
    gauge = ba.Gauge.free()  # as Ceres on BAL: LM damping handles the gauge
    options = ba.SolveOptions(loss="trivial", max_steps=MAX_ITERATIONS, ftol=FTOL, covariance=False,
                              linear_solver=linear_solver)
    rss_before = _peak_rss_mb()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = ba.solve(problem, refine=ba.Refine(intrinsics="all"), gauge=gauge, options=options, throw=False)
        wall = time.perf_counter() - t0
        s = result.summary
        runs.append({"wall_s": wall, "compile_s": float(s.compile_time_s), "solve_s": float(s.solve_time_s),
                     "iterations": int(s.iterations), "termination": str(s.termination),
                     "solver_final_cost": float(s.final_cost), "solver_initial_cost": float(s.initial_cost),
                     "linear_solver_used": s.linear_solver,
                     "covariance_time_s": s.covariance_time_s})
    final = bal_arrays_from_problem(result.problem)
    best = min(runs, key=lambda r: r["solve_s"])
    return {**best, "compile_s": runs[0]["compile_s"], "compile_s_cached": runs[-1]["compile_s"] if repeats > 1 else None,
            "final_cost": _cost(final), "rss_before_solve_mb": rss_before, "runs": runs,
            "gauge": gauge.kind, "linear_solver": linear_solver,
            "device": str(jax.devices()[0]), "jax": jax.__version__,
            "cpu_sync_dispatch": bool(sync_dispatch)}


def _ry_pi(x):
    """Rotation by 180 deg about y: (x, y, z) -> (-x, y, -z) (BAL camera frame <-> COLMAP's)."""
    return x * np.array([-1.0, 1.0, -1.0])


def _build_colmap(arrays: dict):
    import pycolmap

    cams, pts, ci, pi, px = (arrays[k] for k in ARRAY_KEYS)
    rec = pycolmap.Reconstruction()
    order = np.lexsort((pi, ci))
    ci_s, px_s = ci[order], px[order]
    starts = np.searchsorted(ci_s, np.arange(len(cams) + 1))
    point2d_idx = np.empty(len(ci), dtype=np.int64)
    R = np.stack([np.eye(3)] * len(cams))
    # R(r) column-wise from Rodrigues on the basis vectors
    for k in range(3):
        e = np.zeros((len(cams), 3))
        e[:, k] = 1.0
        R[:, :, k] = rodrigues_rotate(cams[:, :3], e)
    for i in range(len(cams)):
        f, k1, k2 = cams[i, 6:9]
        cam = pycolmap.Camera(camera_id=i + 1, model="RADIAL", width=2000, height=2000,
                              params=[f, 0.0, 0.0, k1, k2])
        rec.add_camera_with_trivial_rig(cam)
        kp = px_s[starts[i]:starts[i + 1]] * np.array([-1.0, 1.0])
        img = pycolmap.Image(name=f"cam{i}", keypoints=kp, camera_id=i + 1, image_id=i + 1)
        Rc = _ry_pi(R[i].T).T  # diag(-1, 1, -1) @ R
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(Rc), _ry_pi(cams[i, 3:6]))
        rec.add_image_with_trivial_frame(img, pose)
        point2d_idx[order[starts[i]:starts[i + 1]]] = np.arange(starts[i + 1] - starts[i])
    by_point = np.argsort(pi, kind="stable")
    pstarts = np.searchsorted(pi[by_point], np.arange(len(pts) + 1))
    point_ids = np.empty(len(pts), dtype=np.int64)
    for j in range(len(pts)):
        track = pycolmap.Track()
        for k in by_point[pstarts[j]:pstarts[j + 1]]:
            track.add_element(int(ci[k]) + 1, int(point2d_idx[k]))
        point_ids[j] = rec.add_point3D(pts[j], track)
    return rec, point_ids


def _angle_axis_from_matrix(R: np.ndarray) -> np.ndarray:
    """Angle-axis rows (n, 3) from rotation matrices (n, 3, 3) via quaternions (stable)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def run_ceres(arrays: dict, repeats: int) -> dict:
    import pycolmap
    import pycolmap.pyceres

    runs = []
    rss_before = None
    for _ in range(repeats):
        rec, point_ids = _build_colmap(arrays)
        opts = pycolmap.BundleAdjustmentOptions()
        opts.refine_focal_length, opts.refine_principal_point, opts.refine_extra_params = True, False, True
        opts.print_summary = False
        c = opts.ceres
        c.auto_select_solver_type = False
        c.loss_function_type = pycolmap.LossFunctionType.TRIVIAL
        so = c.solver_options
        so.linear_solver_type = pycolmap.pyceres.LinearSolverType.SPARSE_SCHUR
        so.num_threads = 2
        so.function_tolerance, so.gradient_tolerance, so.parameter_tolerance = FTOL, 1e-10, 1e-8
        so.max_num_iterations = MAX_ITERATIONS
        so.minimizer_progress_to_stdout = False
        config = pycolmap.BundleAdjustmentConfig()
        for i in range(len(arrays["cameras"])):
            config.add_image(i + 1)
        adjuster = pycolmap.create_default_ceres_bundle_adjuster(opts, config, rec)
        rss_before = _peak_rss_mb()
        t0 = time.perf_counter()
        summary = adjuster.solve()
        wall = time.perf_counter() - t0
        cs = summary.ceres_summary
        runs.append({"wall_s": wall, "compile_s": 0.0, "solve_s": wall,
                     "iterations": int(cs.num_successful_steps + cs.num_unsuccessful_steps),
                     "termination": str(cs.termination_type).split(".")[-1].lower(),
                     "solver_final_cost": float(cs.final_cost), "solver_initial_cost": float(cs.initial_cost),
                     "linear_solver": str(cs.linear_solver_type_used)})
    n = len(arrays["cameras"])
    R = np.empty((n, 3, 3))
    t = np.empty((n, 3))
    intr = np.empty((n, 3))
    for i in range(n):
        pose = rec.image(i + 1).cam_from_world()
        M = pose.matrix()
        R[i] = _ry_pi(M[:, :3].T).T
        t[i] = _ry_pi(M[:, 3])
        p = rec.camera(i + 1).params
        intr[i] = [p[0], p[3], p[4]]
    pts = np.stack([rec.point3D(int(pid)).xyz for pid in point_ids])
    final = dict(arrays, cameras=np.concatenate([_angle_axis_from_matrix(R), t, intr], axis=1), points=pts)
    best = min(runs, key=lambda r: r["solve_s"])
    return {**best, "final_cost": _cost(final), "rss_before_solve_mb": rss_before, "runs": runs,
            "ceres": pycolmap.__ceres_version__, "pycolmap": pycolmap.__version__}


def _scipy_residuals(x, n_cam, n_pt, ci, pi, px):
    cams = x[: 9 * n_cam].reshape(n_cam, 9)
    pts = x[9 * n_cam :].reshape(n_pt, 3)
    c = cams[ci]
    P = rodrigues_rotate(c[:, :3], pts[pi]) + c[:, 3:6]
    p = -P[:, :2] / P[:, 2:3]
    r2 = np.sum(p * p, 1)
    return ((c[:, 6] * (1 + c[:, 7] * r2 + c[:, 8] * r2 * r2))[:, None] * p - px).ravel()


def _scipy_sparsity(n_cam, n_pt, ci, pi):
    """Jacobian sparsity (2 n_obs, 9 n_cam + 3 n_pt): the cookbook's pattern, built as COO."""
    from scipy.sparse import coo_matrix

    n_obs = len(ci)
    rows = np.repeat(np.arange(2 * n_obs), 12)
    cols_obs = np.concatenate([ci[:, None] * 9 + np.arange(9), 9 * n_cam + pi[:, None] * 3 + np.arange(3)], axis=1)
    cols = np.repeat(cols_obs, 2, axis=0).ravel()
    A = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(2 * n_obs, 9 * n_cam + 3 * n_pt))
    return A.tocsr()


def run_scipy(arrays: dict, repeats: int) -> dict:
    import scipy
    from scipy.optimize import least_squares

    cams, pts, ci, pi, px = (arrays[k] for k in ARRAY_KEYS)
    n_cam, n_pt = len(cams), len(pts)
    x0 = np.concatenate([cams.ravel(), pts.ravel()])
    A = _scipy_sparsity(n_cam, n_pt, ci, pi)
    rss_before = _peak_rss_mb()
    t0 = time.perf_counter()
    # max_nfev: trf evaluates the function once per iteration (plus rejected steps)
    res = least_squares(_scipy_residuals, x0, jac_sparsity=A, x_scale="jac", method="trf", ftol=FTOL,
                        xtol=1e-8, gtol=1e-10, max_nfev=MAX_ITERATIONS, args=(n_cam, n_pt, ci, pi, px))
    wall = time.perf_counter() - t0
    final = dict(arrays, cameras=res.x[: 9 * n_cam].reshape(n_cam, 9), points=res.x[9 * n_cam :].reshape(n_pt, 3))
    return {"wall_s": wall, "compile_s": 0.0, "solve_s": wall, "iterations": int(res.nfev),
            "termination": {0: "max_steps", 1: "gtol", 2: "converged", 3: "xtol", 4: "converged"}.get(res.status, str(res.status)),
            "solver_final_cost": float(res.cost), "final_cost": _cost(final), "rss_before_solve_mb": rss_before,
            "scipy": scipy.__version__}


WORKERS = {"jaxcal": run_jaxcal, "ceres": run_ceres, "scipy": run_scipy}


def worker_main(solver: str, npz: str, out_json: str, repeats: int, linear_solver: str) -> None:
    arrays = dict(np.load(npz))
    kwargs = {"linear_solver": linear_solver} if solver == "jaxcal" else {}
    rec = WORKERS[solver](arrays, repeats, **kwargs)
    rec["initial_cost"] = _cost(arrays)
    rec["peak_rss_mb"] = _peak_rss_mb()
    Path(out_json).write_text(json.dumps(rec, default=str))


# ----------------------------------------------------------------------------- driver


def load_problems(names, tmp: Path) -> list[tuple[str, Path, dict]]:
    """[(name, npz path, info)]: the BAL arrays of every problem saved for the workers."""
    out = []
    for name in names:
        if name == "ladybug-49":
            src = next((p for p in LADYBUG_CANDIDATES if p.exists()), None)
            if src is None:
                print(f"skipping ladybug-49: {LADYBUG_CANDIDATES[0]} is missing", file=sys.stderr)
                continue
            import jax

            jax.config.update("jax_enable_x64", True)
            from jaxcal.io.bal import bal_arrays_from_problem, read_bal

            problem = read_bal(src, points_behind="drop")
            arrays = bal_arrays_from_problem(problem)
            info = {"source": str(src), "dropped_points": int(len(problem.meta.get("dropped_points", []))),
                    "dropped_observations": int(problem.meta.get("dropped_observations", 0))}
        else:
            make, source = GENERATED[name]
            d = make(0)
            arrays = {k: d[k] for k in ARRAY_KEYS}
            info = {"source": source, "seed": 0}
        info.update(num_cameras=len(arrays["cameras"]), num_points=len(arrays["points"]),
                    num_observations=len(arrays["pixels"]),
                    mean_images_per_point=len(arrays["pixels"]) / len(arrays["points"]))
        path = tmp / f"{name}.npz"
        np.savez(path, **arrays)
        out.append((name, path, info))
    return out


def run_one(solver, npz, tmp, timeout_s, repeats, linear_solver, tag="") -> dict:
    out_json = tmp / f"{npz.stem}-{solver}{tag}.json"
    cmd = [sys.executable, "-m", "benchmarks.bal", "--worker", solver, str(npz), str(out_json),
           "--repeats", str(repeats), "--linear-solver", linear_solver]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               JAXCAL_BENCH_CACHE=str(tmp / "jax-cache"))
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, timeout=timeout_s, capture_output=True, text=True)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "timeout_s": timeout_s, "wall_s": time.perf_counter() - t0}
    if proc.returncode != 0 or not out_json.exists():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-8:]
        return {"status": "error", "returncode": proc.returncode, "stderr_tail": tail}
    return {"status": "ok", **json.loads(out_json.read_text())}


def _ratio(a, b):
    return None if a is None or b in (None, 0) else a / b


def add_ratios(rows: list[dict]) -> None:
    ref = {r["problem"]: r for r in rows if r["solver"] == "ceres" and r["status"] == "ok"}
    for r in rows:
        c = ref.get(r["problem"])
        if r["status"] != "ok" or c is None:
            continue
        r["final_cost_rel_vs_ceres"] = (r["final_cost"] - c["final_cost"]) / c["final_cost"]
        r["solve_time_ratio_vs_ceres"] = _ratio(r["solve_s"], c["solve_s"])
        r["peak_rss_ratio_vs_ceres"] = _ratio(r["peak_rss_mb"], c["peak_rss_mb"])
        if r.get("peak_rss_mb_cached_compile") is not None:
            r["peak_rss_cached_compile_ratio_vs_ceres"] = _ratio(r["peak_rss_mb_cached_compile"],
                                                                 c["peak_rss_mb"])


def _compile(r) -> str:
    if r["solver"] != "jaxcal":
        return "—"
    cached = r.get("compile_s_cached")
    return f"{r['compile_s']:.1f}" + (f" ({cached:.1f})" if cached is not None else "")


def markdown_table(rows: list[dict]) -> str:
    head = ("| problem (cams / pts / obs) | solver | final cost | vs Ceres (rel) | iters | compile s (cached) "
            "| solve s | solve / Ceres | peak RSS MB | RSS / Ceres | RSS cached compile / Ceres | termination |")
    lines = [head, "|" + "---|" * 12]
    f = lambda v, fmt: "—" if v is None else format(v, fmt)  # noqa: E731
    for r in rows:
        size = f"{r['problem']} ({r['num_cameras']} / {r['num_points']} / {r['num_observations']})"
        if r["status"] != "ok":
            why = f"timeout > {r['timeout_s']:.0f} s" if r["status"] == "timeout" else "error"
            lines.append(f"| {size} | {r['solver']} | {why} |" + " |" * 10)
            continue
        lines.append(f"| {size} | {r['solver']} | {r['final_cost']:.8g} | {f(r.get('final_cost_rel_vs_ceres'), '+.1e')} "
                     f"| {r['iterations']} | {_compile(r)} | {r['solve_s']:.2f} "
                     f"| {f(r.get('solve_time_ratio_vs_ceres'), '.2f')} | {r['peak_rss_mb']:.0f} "
                     f"| {f(r.get('peak_rss_ratio_vs_ceres'), '.2f')} "
                     f"| {f(r.get('peak_rss_cached_compile_ratio_vs_ceres'), '.2f')} | {r['termination']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bal", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="Ladybug-49 and synthetic-50 only")
    ap.add_argument("--problems", nargs="+", default=None, choices=("ladybug-49", *GENERATED),
                    help=f"problems to run (default: {' '.join(FULL)})")
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=SOLVERS)
    ap.add_argument("--repeats", type=int, default=1, help="solves per process; the minimum solve time is kept")
    ap.add_argument("--scipy-timeout", type=float, default=600.0, help="wall-clock cap for scipy (s)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall-clock cap for jaxcal/Ceres (s)")
    ap.add_argument("--linear-solver", default="auto", choices=("auto", "cholesky", "dense_cholesky", "banded_cholesky", "sparse_cholesky", "pcg"))
    ap.add_argument("--no-cached-run", action="store_true",
                    help="skip the second jaxcal process that times a cached compile")
    ap.add_argument("--async-dispatch", action="store_true",
                    help="jaxcal with JAX's default asynchronous CPU dispatch (the library default; "
                         "the CLI and this benchmark otherwise dispatch synchronously)")
    ap.add_argument("--label", default=None, help="results file name suffix (default quick/full)")
    ap.add_argument("--worker", nargs=3, metavar=("SOLVER", "NPZ", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker_main(*args.worker, repeats=args.repeats, linear_solver=args.linear_solver)
        return 0

    if args.async_dispatch:
        os.environ["JAXCAL_BENCH_ASYNC"] = "1"
    names = args.problems or (["ladybug-49", "synthetic-50"] if args.quick else list(FULL))
    rows = []
    with tempfile.TemporaryDirectory(prefix="jaxcal-bal-bench-") as tmp:
        tmp = Path(tmp)
        for name, npz, info in load_problems(names, tmp):
            for solver in args.solvers:
                timeout = args.scipy_timeout if solver == "scipy" else args.timeout
                print(f"[bal] {name}: {solver} ...", file=sys.stderr, flush=True)
                r = run_one(solver, npz, tmp, timeout, args.repeats, args.linear_solver)
                if solver == "jaxcal" and r["status"] == "ok" and not args.no_cached_run:
                    # a second process with the persistent compilation cache filled by the first
                    r2 = run_one(solver, npz, tmp, timeout, 1, args.linear_solver, tag="-cached")
                    if r2["status"] == "ok":
                        r["compile_s_cached"] = r2["compile_s"]
                        r["solve_s_second_process"] = r2["solve_s"]
                        # the same solve without the XLA compiler's transient memory
                        r["peak_rss_mb_cached_compile"] = r2["peak_rss_mb"]
                r.update(problem=name, solver=solver, **info)
                if r["status"] != "ok":
                    print(f"[bal] {name}: {solver} {r['status']}: {r.get('stderr_tail', '')}", file=sys.stderr)
                rows.append(r)
    add_ratios(rows)
    table = markdown_table(rows)
    label = args.label or ("quick" if args.quick else "full")
    RESULTS.mkdir(exist_ok=True)
    meta = {"benchmark": "bal", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": "python -m benchmarks --only bal " + " ".join(argv if argv is not None else sys.argv[1:]),
            "host": platform.node(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "loadavg_start": os.getloadavg(), "ftol": FTOL, "max_iterations": MAX_ITERATIONS,
            "units": {"final_cost": "px^2 (0.5 sum r^2, recomputed by one numpy Snavely projection)",
                      "solve_s": "s, lower is better", "compile_s": "s", "peak_rss_mb": "MiB (VmHWM of the solver process: data, imports and solve)",
                      "peak_rss_mb_cached_compile": "MiB (VmHWM of a second jaxcal process whose compile hits the persistent cache)"}}
    out = RESULTS / f"bal-{label}.json"
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2, default=str) + "\n")
    print(table)
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
