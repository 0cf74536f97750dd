"""Running a sweep: tasks of (scenario, cell, trial batch) on Dask workers or serially.

Each task simulates (or takes from this process's cache) the scenario's block, solves its
trials with the simulator's compiled solve and returns one row per trial. Compiled solves,
blocks, pre-calibrations and check-point triangulators live in module-level caches of the
process that runs the task (a Dask worker process, or this one with `serial=True`), so a
worker compiles once per block structure, not once per task. On Dask, the first task of each
structure runs before the others of that structure are submitted: its compile lands in the
persistent compilation cache (jaxcal.runtime.x64.enable_x64_and_cache, shared by local workers), so
the other workers load the executable instead of compiling it again.

Output folder DIR (streamed: a killed run loses no finished task):
  DIR/parts/<task_id>.csv   rows of one finished task (written atomically)
  DIR/results.csv           all parts, rebuilt after every finished task
  DIR/sweep.json            {tasks_total, tasks_done, tasks_failed, rows, wall_s,
                             resumed_tasks, config_hash, ...}
  DIR/report.md, DIR/axis_<key>.png   summary (written at the end)

A rerun with the same config skips finished tasks (resumed_tasks); a DIR holding another
sweep (a different config hash) or anything else is refused unless overwrite, which replaces
it (never merges).

Dask: `distributed.LocalCluster(n_workers, threads_per_worker=1, processes=True)` by
default. Processes, not threads: XLA:CPU executions started concurrently from several Python
threads of one process can deadlock XLA's thread pool (see jaxcal/sim/dome.py `_run_jobs`).
`scheduler="tcp://host:8786"` uses an existing cluster (its workers need jaxcal installed).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .config import SweepConfig, load_sweep

METRICS = ("z_rmse_m", "xy_rmse_m", "dome_amplitude_m", "z_mean_m", "rms_px", "iterations")
KILL_ONCE_ENV = "JAXCAL_SWEEP_TEST_KILL_ONCE"
"""Test-only hook: a marker path; the first task that finds it missing creates it and kills
its own process (SIGKILL), to test that Dask reruns a killed worker's task."""


@dataclasses.dataclass(frozen=True)
class Task:
    """One unit of work: trials [trial_start, trial_stop) of one scenario in one cell."""

    task_id: str
    scenario: object  # jaxcal.sim.dome.Scenario (the cell's values applied)
    cell: int
    cell_values: tuple[tuple[str, object], ...]
    trial_start: int
    trial_stop: int
    session: object  # CheckerboardSession for pre-calibration scenarios


def make_tasks(cfg: SweepConfig) -> list[Task]:
    """Every task of the sweep, grouped by block design (tasks sharing a compiled solve are
    neighbours, so a serial run and each worker reuse compiles)."""
    tasks = []
    for ci, cell in enumerate(cfg.cells):
        for si, sc in enumerate(cfg.scenarios[ci]):
            for b in range(cfg.batches_per_cell):
                k0 = b * cfg.batch
                k1 = min(cfg.trials, k0 + cfg.batch)
                safe = re.sub(r"[^A-Za-z0-9_.-]", "_", sc.name)
                tasks.append(Task(f"c{ci:04d}-s{si:02d}-{safe}-t{k0:04d}-{k1:04d}", sc, ci, cell.values,
                                  k0, k1, cfg.session))
    order = {}
    for t in tasks:
        order.setdefault(t.scenario.design, len(order))
    return sorted(tasks, key=lambda t: (order[t.scenario.design], t.task_id))


# ------------------------------------------------------------------ the task (in a worker)

_CACHE: dict = {}  # (what, key) -> triangulator / pre-calibration / vmapped core, per process


def _cached(key, make):
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def _kill_once_hook() -> None:
    marker = os.environ.get(KILL_ONCE_ENV)
    if marker and not os.path.exists(marker):
        Path(marker).write_text(f"killed pid {os.getpid()}\n")
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def _solve_loop(problems, names, loss):
    from ..sim._solve import solve_problem

    outs = [solve_problem(p, names, covariance=False, loss=loss) for p in problems]
    states = {k: np.stack([getattr(o, k) for o in outs]) for k in ("intrinsics", "quat_wxyz", "translation")}
    info = [(o.termination, o.rms_px, o.iterations) for o in outs]
    return states, info


def _solve_together(problems, names, loss, design, method):
    """The task's trials in one call: "batched" (one shared linearisation) or "vmap"."""
    import jax

    from ..ba.batched import solve_batch
    from ..ba.result import termination_of
    from ..sim import montecarlo

    core = _cached(("core", design, names, loss), lambda: montecarlo.make_core(problems[0], names, loss=loss))
    vals, in_axes = montecarlo.batch_values(core, problems)
    if method == "batched":
        out = solve_batch(core, vals, in_axes)
    else:
        axes_key = tuple(jax.tree_util.tree_leaves(in_axes, is_leaf=lambda x: x is None))
        fn = _cached(("vmapped", design, names, loss, axes_key, len(problems)),
                     lambda: montecarlo.vmapped(core, in_axes))
        out = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(fn(vals)))
    n = len(problems)
    states = {"intrinsics": out["intrinsics"].reshape(n, -1, out["intrinsics"].shape[-1])[:, 0],
              "quat_wxyz": out["quat_wxyz"], "translation": out["translation"]}
    info = []
    for k in range(n):
        term, _ = termination_of(core.plan, {key: v[k] for key, v in out.items() if np.ndim(v)})
        info.append((term, float("nan"), int(out["num_steps"][k])))
    return states, info


def run_task(task: Task) -> list[dict]:
    """Solve the task's trials; one row per trial (the table's columns, see `columns`)."""
    from ..runtime.x64 import enable_x64_and_cache

    enable_x64_and_cache()
    _kill_once_hook()
    import jax
    import jax.numpy as jnp

    from ..sim.block import draw_noise, make_problem
    from ..sim.checkpoints import checkpoint_triangulator, evaluate
    from ..sim.dome import get_block, precalibrate, scenario_inputs

    sc = task.scenario
    t0 = time.perf_counter()
    block = get_block(sc.design)
    precal = None
    if sc.calibration.startswith("precal"):
        precal = _cached(("precal", sc.design.camera, sc.refine, task.session),
                         lambda: precalibrate(sc.design, sc.refine, task.session))
    intr0, prior, names = scenario_inputs(sc, block, precal)
    problems = [make_problem(block, sc.noise, draws=draw_noise(block, sc.noise, [sc.seed, k]),
                             intrinsics=intr0, intrinsic_prior=prior, gcp=sc.use_gcp)
                for k in range(task.trial_start, task.trial_stop)]
    if sc.mc_method in ("batched", "vmap") and len(problems) > 1:
        states, info = _solve_together(problems, tuple(names), sc.loss, sc.design, sc.mc_method)
    else:
        states, info = _solve_loop(problems, tuple(names), sc.loss)
    tri = _cached(("tri", sc.design), lambda: checkpoint_triangulator(block))
    pix = np.stack([p.check_obs_pixels for p in problems])
    X = np.asarray(jax.vmap(tri)(jnp.asarray(states["intrinsics"]), jnp.asarray(states["quat_wxyz"]),
                                 jnp.asarray(states["translation"]), jnp.asarray(pix)))
    dt = (time.perf_counter() - t0) / len(problems)
    rows = []
    for j, k in enumerate(range(task.trial_start, task.trial_stop)):
        met, _ = evaluate(block, states["intrinsics"][j], X[j])
        term, rms, iters = info[j]
        row = {"scenario": sc.name, "cell": task.cell, "trial": k}
        row.update({key: v for key, v in task.cell_values})
        row.update(z_rmse_m=float(met["z_rmse_m"]), xy_rmse_m=float(met["xy_rmse_m"]),
                   dome_amplitude_m=float(met["dome_amplitude_m"]), z_mean_m=float(met["z_mean_m"]),
                   rms_px=float(rms), iterations=int(iters), converged=term == "converged",
                   termination=term, task_id=task.task_id, time_s=dt)
        rows.append(row)
    return rows


# ------------------------------------------------------------------------ the table


def columns(axis_names) -> list[str]:
    """Column order of results.csv."""
    return (["scenario", "cell", "trial", *axis_names, *METRICS[:4], "converged", "rms_px", "iterations",
             "termination", "task_id", "time_s"])


def _cell_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    if isinstance(v, list | tuple):
        return json.dumps(list(v))
    return str(v)


def _csv_text(rows, cols) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell_text(r.get(c, "")) for c in cols])
    return buf.getvalue()


def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a results.csv (or a part) with numbers, booleans and lists parsed back."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))

    def parse(k, v):
        if k in ("scenario", "termination", "task_id"):
            return v
        if v in ("true", "false"):
            return v == "true"
        try:
            return json.loads(v)
        except ValueError:
            return v

    return [{k: parse(k, v) for k, v in r.items()} for r in rows]


# ------------------------------------------------------------------------- the run


class SweepError(ValueError):
    """Bad input or an unusable output folder / scheduler (one line)."""


def _prepare_out(out: Path, cfg: SweepConfig, overwrite: bool) -> set[str]:
    """Create/replace/resume DIR; returns the ids of finished tasks (parts present)."""
    _prepare_check(out, cfg, overwrite)
    if overwrite and out.is_dir() and any(out.iterdir()):
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
        shutil.rmtree(old, ignore_errors=True)
    (out / "parts").mkdir(parents=True, exist_ok=True)
    return {p.stem for p in (out / "parts").glob("*.csv")}


class _Table:
    """results.csv kept in memory (parts read once) and rewritten atomically, at most every
    `every_s` seconds while tasks stream in (the parts are the record; the table follows)."""

    def __init__(self, out: Path, task_ids, cols, every_s: float = 1.0):
        self.out, self.ids, self.cols, self.every_s = out, list(task_ids), cols, every_s
        self.rows: dict[str, list] = {}
        for tid in self.ids:
            p = out / "parts" / f"{tid}.csv"
            if p.is_file():
                with open(p, newline="") as f:
                    self.rows[tid] = list(csv.reader(f))[1:]
        self.last = -np.inf

    def add(self, task_id: str, part_text: str) -> None:
        self.rows[task_id] = list(csv.reader(io.StringIO(part_text)))[1:]

    @property
    def num_rows(self) -> int:
        return sum(len(r) for r in self.rows.values())

    def write(self, force: bool = False) -> None:
        from .._fileio import atomic_write_text

        if not force and time.perf_counter() - self.last < self.every_s:
            return
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.cols)
        for tid in self.ids:
            w.writerows(self.rows.get(tid, ()))
        atomic_write_text(self.out / "results.csv", buf.getvalue())
        self.last = time.perf_counter()


def _connect(scheduler, workers: int, timeout_s: float):
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("Dask's distributed is not installed: pip install distributed, or run the "
                         "tasks in this process with --serial.") from None

    if scheduler:
        try:
            return Client(scheduler, timeout=timeout_s), None
        except (OSError, TimeoutError, ValueError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise SweepError(f"--scheduler {scheduler}: no Dask scheduler answered within {timeout_s:g} s "
                             f"({msg}); check the address (tcp://host:8786) and that the scheduler "
                             "runs.") from None
    import dask

    # Dask's nanny sets OMP/MKL/OPENBLAS_NUM_THREADS=1 in its workers; numpy's BLAS then rounds
    # the simulator's large products differently from this process (z RMSE 2e-11 m apart), so
    # local workers keep this process's settings: the same tasks give the same bits here and
    # in a --serial run
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    for key in _BLAS_THREADS:
        environ.pop(key, None)
        if key in os.environ:
            environ[key] = os.environ[key]
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


_BLAS_THREADS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def run_sweep(config: str | os.PathLike, out: str | os.PathLike, *, workers: int = 2,
              scheduler: str | None = None, serial: bool = False, overwrite: bool = False,
              connect_timeout_s: float = 10.0, retries: int = 2, progress=None,
              plots: bool = True) -> dict:
    """Run (or resume) the sweep of `config` into folder `out`; returns sweep.json's dict.

    serial: run the tasks one after another in this process (no Dask), the baseline of the
    Dask speed-up. workers: LocalCluster worker processes (ignored with `scheduler` or
    serial). retries: Dask retries of a task that raised; a task whose worker died is
    rescheduled by the scheduler itself. Raises SweepError (ValueError) on bad input.
    """
    from .._fileio import atomic_write_json, atomic_write_text

    say = progress or (lambda msg: None)
    try:
        cfg = load_sweep(config)
    except ValueError as e:
        raise SweepError(str(e)) from None
    if workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}.")
    out = Path(out)
    tasks = make_tasks(cfg)
    ids = [t.task_id for t in tasks]
    cols = columns(cfg.axis_names)
    t0 = time.perf_counter()
    client = cluster = None
    if not serial:  # connect first: a dead scheduler must not touch --out
        _prepare_check(out, cfg, overwrite)
        client, cluster = _connect(scheduler, workers, connect_timeout_s)
    try:
        done_before = _prepare_out(out, cfg, overwrite) & set(ids)
        todo = [t for t in tasks if t.task_id not in done_before]
        state = dict(config=str(config), title=cfg.title, config_hash=cfg.config_hash,
                     axes={k: list(v) for k, v in cfg.axes}, scenarios=list(cfg.scenario_names),
                     trials_per_cell=cfg.trials, trials_per_task=cfg.batch, cells=len(cfg.cells),
                     tasks_total=len(tasks), tasks_done=len(done_before), tasks_failed=0,
                     resumed_tasks=len(done_before), rows=0, wall_s=0.0, failures={},
                     mode="serial" if serial else (f"scheduler {scheduler}" if scheduler
                                                   else f"LocalCluster({workers} processes)"))
        table = _Table(out, ids, cols)
        table.write(force=True)
        state["rows"] = table.num_rows
        atomic_write_json(out / "sweep.json", state)
        say(f"{cfg.title}: {len(tasks)} tasks ({len(cfg.cells)} cells x {len(cfg.scenario_names)} "
            f"scenarios x {cfg.batches_per_cell} batches of <= {cfg.batch} trials); "
            f"{len(done_before)} already done, {len(todo)} to run ({state['mode']})")

        def finished(task_id, rows=None, error=None):
            if error is None:
                text = _csv_text(rows, cols)
                atomic_write_text(out / "parts" / f"{task_id}.csv", text)
                table.add(task_id, text)
                state["tasks_done"] += 1
                z = np.sqrt(np.mean([r["z_rmse_m"] ** 2 for r in rows]))
                note = f"Z RMSE {1000 * z:.1f} mm, {sum(r['converged'] for r in rows)}/{len(rows)} converged"
            else:
                state["tasks_failed"] += 1
                state["failures"][task_id] = error
                note = f"FAILED: {error}"
            table.write(force=state["tasks_done"] + state["tasks_failed"] == len(todo) + len(done_before))
            state["rows"] = table.num_rows
            state["wall_s"] = time.perf_counter() - t0
            atomic_write_json(out / "sweep.json", state)
            n = state["tasks_done"] + state["tasks_failed"]
            say(f"[{n}/{len(tasks)}] {task_id}: {note} ({state['wall_s']:.1f} s)")

        if serial:
            for t in todo:
                try:
                    rows = run_task(t)
                except Exception as e:  # a failed task is recorded, the sweep goes on
                    finished(t.task_id, error=f"{type(e).__name__}: {e}")
                else:
                    finished(t.task_id, rows)
        else:
            from distributed import as_completed

            # one task per block structure first; the rest of a structure's tasks follow once
            # it has finished, so its compiled solve is in the persistent compilation cache
            # (shared by local workers) and other workers load it instead of compiling again
            groups: dict = {}
            for t in todo:
                groups.setdefault(t.scenario.design, []).append(t)
            futs, later = {}, {}

            def submit(t):
                fut = client.submit(run_task, t, key=f"jaxcal-sweep-{cfg.config_hash}-{t.task_id}",
                                    retries=retries, pure=False)
                futs[fut] = t.task_id
                return fut

            for g in groups.values():
                later[g[0].task_id] = g[1:]
            queue = as_completed([submit(g[0]) for g in groups.values()])
            for fut in queue:
                tid = futs[fut]
                for t in later.pop(tid, ()):
                    queue.add(submit(t))
                try:
                    rows = fut.result()
                except Exception as e:  # incl. KilledWorker after repeated worker deaths
                    finished(tid, error=f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
                else:
                    finished(tid, rows)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    table.write(force=True)
    state["rows"] = table.num_rows
    state["wall_s"] = time.perf_counter() - t0
    atomic_write_json(out / "sweep.json", state)
    if plots:
        from .summary import write_summary

        write_summary(out, cfg, read_results(out / "results.csv"), state)
    return state


def _prepare_check(out: Path, cfg: SweepConfig, overwrite: bool) -> None:
    """The refusals of `_prepare_out`, without changing anything."""
    from .._fileio import OutputFolder

    meta = out / "sweep.json"
    if not out.exists() or not out.is_dir():  # a file, under a file, an unwritable parent
        try:
            OutputFolder(out, overwrite).check()
        except ValueError as e:
            raise SweepError(str(e)) from None
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        same = False
        if meta.is_file():
            try:
                same = json.loads(meta.read_text()).get("config_hash") == cfg.config_hash
            except ValueError:
                pass
        if not same:
            what = "a different sweep (config hash differs)" if meta.is_file() else "files that are not a sweep"
            raise SweepError(f"--out {out} holds {what}; pass --overwrite to replace it, or choose "
                             "another --out.")


def print_progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
