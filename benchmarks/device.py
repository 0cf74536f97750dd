"""Device benchmark: the BAL suite, the Monte Carlo benchmark and Ceres, on whatever devices
JAX sees, in one unattended run (< 10 minutes on a GPU machine); `--sweep`: the Dask target.

Run:  python -m benchmarks.device [--quick] [--budget-s 540] [--parts bal montecarlo]
      python -m benchmarks.device --sweep [--quick]

Parts (each jaxcal/Ceres solve in its own subprocess with a wall-clock cap, so one slow
problem never eats the budget of the others; whatever does not fit in the remaining budget is
recorded as skipped, never silently left out):
* bal: `benchmarks/bal.py`'s workers on Ladybug-49, synthetic-250, the 1000-image UAV grid
  (benchmarks/uav_grid.py), synthetic-1000 and a synthetic 3000-camera / 5M-observation
  block (benchmarks/synthetic_bal.py); jaxcal on JAX's default device (GPU when present), Ceres
  (pycolmap, if installed) on the CPU with bal.py's thread count. `--quick`: Ladybug-49 and
  synthetic-50.
* montecarlo: `benchmarks/sim_montecarlo.py` (loop vs batched vs vmap; `--quick`: its quick block).
* sharding: `benchmarks/sharding.py` (the block solved on 1 and on all devices JAX sees; with one
  device, a correctness run on 4 simulated CPU devices, which measures no scaling).

`--sweep`: a 24-task sweep (one block structure, 12 cells x 2 batches) run by `jaxcal sweep`
with 2 LocalCluster workers vs `--serial` (the same tasks one after another in one process),
each in a fresh process with an empty persistent compilation cache (compiles counted on both
sides); target dask_wall / serial_wall <= 0.7.

Writes benchmarks/results/device-<date>[-quick|-sweep].json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
BAL_FULL = ("ladybug-49", "synthetic-250", "uav-grid-1000", "synthetic-1000", "synthetic-3000")
BAL_QUICK = ("ladybug-49", "synthetic-50")
PART_CAP_S = {"ladybug-49": 60, "synthetic-50": 60, "synthetic-250": 90, "uav-grid-1000": 150,
              "synthetic-1000": 150, "synthetic-3000": 180, "montecarlo": 240, "sharding": 120}
"""Per-run wall-clock caps (s): a run is killed there and recorded as a timeout."""
MIN_RUN_S = 20.0  # a run is not started with less budget than this left
SWEEP_TARGET = 0.7


def _devices() -> dict:
    """What JAX sees (in a subprocess, so this driver never initialises a GPU it then holds)."""
    code = ("import json, jax; d = jax.devices(); print(json.dumps({'backend': jax.default_backend(), "
            "'devices': [str(x) for x in d], 'device_kind': d[0].device_kind, 'jax': jax.__version__}))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        return {"error": (p.stderr or p.stdout).strip().splitlines()[-1:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def _have_ceres() -> bool:
    p = subprocess.run([sys.executable, "-c", "import pycolmap, pycolmap.pyceres"], capture_output=True)
    return p.returncode == 0


class Budget:
    """A deadline shared by the parts; each run gets min(its cap, what is left)."""

    def __init__(self, total_s: float):
        self.t0 = time.perf_counter()
        self.total_s = total_s

    def left(self) -> float:
        return self.total_s - (time.perf_counter() - self.t0)

    def cap(self, name: str) -> float | None:
        left = self.left()
        return None if left < MIN_RUN_S else min(PART_CAP_S.get(name, 120), left)


def _bal_npz(name: str, tmp: Path) -> tuple[Path, dict] | None:
    """The problem saved for bal.py's workers (synthetic-3000 is generated here)."""
    from . import bal

    if name == "synthetic-3000":
        import numpy as np

        from .synthetic_bal import make_synthetic_bal

        d = make_synthetic_bal(3000, 1_200_000, 5_000_000, seed=0)
        arrays = {k: d[k] for k in bal.ARRAY_KEYS}
        info = {"source": "benchmarks/synthetic_bal.py: make_synthetic_bal(3000, 1.2M, 5M)", "seed": 0,
                "num_cameras": 3000, "num_points": len(arrays["points"]),
                "num_observations": len(arrays["pixels"])}
        path = tmp / f"{name}.npz"
        np.savez(path, **arrays)
        return path, info
    got = bal.load_problems([name], tmp)
    return (got[0][1], got[0][2]) if got else None


def run_bal(names, budget: Budget, tmp: Path, say) -> list[dict]:
    from . import bal

    solvers = ["jaxcal"] + (["ceres"] if _have_ceres() else [])
    rows = []
    for name in names:
        if budget.cap(name) is None:
            rows += [{"problem": name, "solver": s, "status": "skipped", "why": "time budget spent"} for s in solvers]
            continue
        t0 = time.perf_counter()
        got = _bal_npz(name, tmp)
        if got is None:
            rows.append({"problem": name, "solver": "-", "status": "skipped", "why": "data file missing"})
            continue
        npz, info = got
        info["generate_s"] = time.perf_counter() - t0
        for solver in solvers:
            cap = budget.cap(name)
            if cap is None:
                rows.append({"problem": name, "solver": solver, "status": "skipped", "why": "time budget spent",
                             **info})
                continue
            say(f"[device] bal {name}: {solver} (cap {cap:.0f} s)")
            r = bal.run_one(solver, npz, tmp, cap, 1, "auto")
            r.update(problem=name, solver=solver, **info)
            rows.append(r)
        npz.unlink(missing_ok=True)
    ok = [r for r in rows if r.get("status") in ("ok", "timeout", "error")]
    bal.add_ratios(ok)
    return rows


def run_montecarlo(quick: bool, budget: Budget, tmp: Path, say) -> dict:
    cap = budget.cap("montecarlo")
    if cap is None:
        return {"status": "skipped", "why": "time budget spent"}
    out = tmp / "mc.json"
    cmd = [sys.executable, "-m", "benchmarks.sim_montecarlo", "--out", str(out)]
    cmd += ["--quick"] if quick else ["--repeats", "1", "--no-vmap"]
    say(f"[device] montecarlo (cap {cap:.0f} s)")
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=cap)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "timeout_s": cap, "wall_s": time.perf_counter() - t0}
    if p.returncode != 0 or not out.exists():
        return {"status": "error", "returncode": p.returncode,
                "stderr_tail": (p.stderr or p.stdout).strip().splitlines()[-8:]}
    return {"status": "ok", "wall_s": time.perf_counter() - t0, **json.loads(out.read_text())}


def run_sharding(quick: bool, budget: Budget, tmp: Path, say) -> dict:
    cap = budget.cap("sharding")
    if cap is None:
        return {"status": "skipped", "why": "time budget spent"}
    out = tmp / "sharding.json"
    import jax

    cmd = [sys.executable, "-m", "benchmarks.sharding", "--out", str(out)]
    cmd += ["--quick"] if quick else []
    if len(jax.devices()) < 2:
        cmd += ["--simulate", "4"]
    say(f"[device] sharding (cap {cap:.0f} s)")
    try:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=cap)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "why": f"> {cap:.0f} s"}
    if p.returncode != 0 or not out.exists():
        return {"status": "error", "why": " / ".join((p.stderr or p.stdout).strip().splitlines()[-3:])}
    return json.loads(out.read_text())


# ------------------------------------------------------------------------------ sweep

SWEEP_TOML = """
title = "device benchmark: 24-task sweep"
[sweep]
trials = {trials}
batch = {batch}
[sweep.axes]
"noise.sigma_px" = [0.3, 0.5, 0.7]
"noise.position_sigma_m" = ["gnss", "rtk"]
seed = [0, 1]
[defaults]
mc_method = "loop"
[defaults.block]
width_m = {width}
length_m = 200.0
height_m = 100.0
num_tie_points = {points}
gcp_layout = "corners"
check_per_side = 4
[defaults.block.camera]
model = "OPENCV"
k1 = -0.02
k2 = 0.01
k3 = 0.0
[[scenario]]
name = "selfcal"
calibration = "self"
"""


def _sweep_once(cfg: Path, out: Path, mode: list[str], tmp: Path, timeout_s: float) -> dict:
    cache = Path(tempfile.mkdtemp(dir=tmp, prefix="jaxcache-"))  # empty: compiles counted
    env = dict(os.environ, JAXCAL_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "jaxcal", "sweep", str(cfg), "--out", str(out), *mode],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "timeout_s": timeout_s}
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return {"status": "error", "returncode": p.returncode,
                "stderr_tail": [ln for ln in p.stderr.splitlines() if "INFO" not in ln][-6:]}
    st = json.loads((out / "sweep.json").read_text())
    return {"status": "ok", "process_wall_s": wall, **{k: st[k] for k in
            ("tasks_total", "tasks_done", "tasks_failed", "rows", "wall_s", "mode")}}


def run_sweep_benchmark(quick: bool, tmp: Path, say, timeout_s: float = 900, batch: int | None = None) -> dict:
    """24 tasks = 12 cells x 2 batches of `batch` trials (default 2; quick: 1 on a smaller block)."""
    batch = batch or (1 if quick else 2)
    trials = 2 * batch
    cfg = tmp / "sweep.toml"
    cfg.write_text(SWEEP_TOML.format(trials=trials, batch=batch, width=160.0 if quick else 240.0,
                                     points=300 if quick else 800))
    from jaxcal.sweep import load_sweep
    from jaxcal.sweep.run import make_tasks

    n_tasks = len(make_tasks(load_sweep(cfg)))
    res = {"tasks": n_tasks, "trials_per_task": batch, "config": cfg.read_text()}
    say(f"[device] sweep: {n_tasks} tasks serially")
    res["serial"] = _sweep_once(cfg, tmp / "serial", ["--serial"], tmp, timeout_s)
    say(f"[device] sweep: {n_tasks} tasks on 2 LocalCluster workers")
    res["dask_2_workers"] = _sweep_once(cfg, tmp / "dask", ["--workers", "2"], tmp, timeout_s)
    s, d = res["serial"], res["dask_2_workers"]
    if s["status"] == d["status"] == "ok":
        res["ratio_dask_over_serial"] = d["wall_s"] / s["wall_s"]
        res["target"] = SWEEP_TARGET
        res["target_met"] = res["ratio_dask_over_serial"] <= SWEEP_TARGET
        from jaxcal.sweep import read_results

        a = {(r["cell"], r["trial"]): r["z_rmse_m"] for r in read_results(tmp / "serial" / "results.csv")}
        b = {(r["cell"], r["trial"]): r["z_rmse_m"] for r in read_results(tmp / "dask" / "results.csv")}
        res["same_rows"] = sorted(a) == sorted(b)
        res["max_abs_z_rmse_diff_m"] = max(abs(a[k] - b[k]) for k in a) if res["same_rows"] else None
    return res


# ------------------------------------------------------------------------------ table


def markdown(rec: dict) -> str:
    f = lambda v, fmt: "—" if v is None else format(v, fmt)  # noqa: E731
    lines = [f"Devices: {rec['devices']}; host CPUs {rec['cpu_count']}, load at start "
             f"{', '.join(f'{x:.1f}' for x in rec['loadavg_start'])}", ""]
    if rec.get("bal") is not None:
        lines += ["| problem (cams / pts / obs) | solver | device | status | final cost | vs Ceres (rel) | "
                  "iters | compile s | solve s | solve / Ceres |", "|" + "---|" * 10]
        for r in rec["bal"]:
            size = (f"{r['problem']} ({r.get('num_cameras', '?')} / {r.get('num_points', '?')} / "
                    f"{r.get('num_observations', '?')})")
            dev = r.get("device", "cpu") if r["solver"] == "jaxcal" else "cpu"
            if r.get("status") != "ok":
                why = r.get("why") or (f"> {r.get('timeout_s', 0):.0f} s" if r.get("status") == "timeout" else "")
                lines.append(f"| {size} | {r['solver']} | {dev} | {r.get('status')} {why} |" + " — |" * 6)
                continue
            lines.append(f"| {size} | {r['solver']} | {dev} | ok | {r['final_cost']:.8g} | "
                         f"{f(r.get('final_cost_rel_vs_ceres'), '+.1e')} | {r['iterations']} | "
                         f"{r['compile_s']:.1f} | {r['solve_s']:.3f} | {f(r.get('solve_time_ratio_vs_ceres'), '.2f')} |")
        lines.append("")
    mc = rec.get("montecarlo")
    if mc is not None:
        if mc.get("status") == "ok":
            m = mc["metrics"]
            vm = (f", vmap {m['vmap_s']['value']:.2f} s (loop/vmap {m['loop_over_vmap']['value']:.2f})"
                  if "vmap_s" in m else "")
            lines.append(f"Monte Carlo ({mc['trials']} trials, {mc['n_img']} images, {mc['device']}): loop "
                         f"{m['loop_s']['value']:.2f} s, batched {m['batched_s']['value']:.2f} s, loop/batched "
                         f"{m['loop_over_batched']['value']:.2f}{vm}")
        else:
            lines.append(f"Monte Carlo: {mc.get('status')} {mc.get('why', '')}")
    sh = rec.get("sharding")
    if sh is not None:
        if sh.get("status") == "measured":
            n = str(sh["devices"])
            lines.append(f"Sharding ({sh['devices']} {'simulated CPU ' if sh['simulated'] else ''}devices, "
                         f"{sh['n_obs']} observations): solve {sh['solve_s']['1']:.3f} s on 1, "
                         f"{sh['solve_s'][n]:.3f} s on {n} (t_1 / t_{n} {sh['strong_scaling']:.2f}"
                         f"{': simulated devices share the cores, not a scaling figure' if sh['simulated'] else ''}); "
                         f"max rel difference {sh['max_rel_dev']:.1e}")
        else:
            lines.append(f"Sharding: {sh.get('status')} ({sh.get('why', '')})")
    sw = rec.get("sweep")
    if sw is not None:
        s, d = sw["serial"], sw["dask_2_workers"]
        if "ratio_dask_over_serial" in sw:
            lines.append(f"Sweep ({sw['tasks']} tasks of {sw['trials_per_task']} trials): serial {s['wall_s']:.1f} s, "
                         f"2 Dask workers {d['wall_s']:.1f} s: ratio {sw['ratio_dask_over_serial']:.2f} "
                         f"(target <= {SWEEP_TARGET}: {'met' if sw['target_met'] else 'NOT met'}); "
                         f"max |z_rmse diff| {f(sw.get('max_abs_z_rmse_diff_m'), '.1e')} m")
        else:
            lines.append(f"Sweep: serial {s['status']}, dask {d['status']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.device", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="Ladybug-49 + synthetic-50, quick Monte Carlo")
    ap.add_argument("--budget-s", type=float, default=540.0, help="total wall-clock budget of the parts (s)")
    ap.add_argument("--parts", nargs="+", default=["bal", "montecarlo", "sharding"],
                    choices=("bal", "montecarlo", "sharding"))
    ap.add_argument("--problems", nargs="+", default=None, help="BAL problems (default: the full or quick set)")
    ap.add_argument("--sweep", action="store_true", help="only the Dask sweep target (2 workers vs serial)")
    ap.add_argument("--sweep-batch", type=int, default=None,
                    help="--sweep: trials per task (default 2): more makes the tasks longer than the compile")
    ap.add_argument("--label", default=None, help="results file suffix")
    args, _ = ap.parse_known_args(argv)
    say = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    date = datetime.datetime.now(datetime.timezone.utc)
    rec = {"benchmark": "device", "date": date.isoformat(timespec="seconds"),
           "command": "python -m benchmarks.device " + " ".join(argv if argv is not None else sys.argv[1:]),
           "host": platform.node(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
           "loadavg_start": os.getloadavg(), "quick": args.quick, "devices": _devices()}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="jaxcal-device-bench-") as tmp:
        tmp = Path(tmp)
        if args.sweep:
            rec["sweep"] = run_sweep_benchmark(args.quick, tmp, say, batch=args.sweep_batch)
        else:
            budget = Budget(args.budget_s)
            rec["budget_s"] = args.budget_s
            if "bal" in args.parts:
                names = args.problems or (BAL_QUICK if args.quick else BAL_FULL)
                rec["bal"] = run_bal(names, budget, tmp, say)
            if "montecarlo" in args.parts:
                rec["montecarlo"] = run_montecarlo(args.quick, budget, tmp, say)
            if "sharding" in args.parts:
                rec["sharding"] = run_sharding(args.quick, budget, tmp, say)
    rec["wall_s"] = time.perf_counter() - t0
    rec["loadavg_end"] = os.getloadavg()
    table = markdown(rec)
    rec["table_md"] = table
    suffix = args.label or (("sweep" + (f"-batch{args.sweep_batch}" if args.sweep_batch else "")) if args.sweep
                            else ("quick" if args.quick else None))
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"device-{date.date().isoformat()}{'-' + suffix if suffix else ''}.json"
    out.write_text(json.dumps(rec, indent=2, default=str) + "\n")
    print(table)
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
