"""Hunt for the in-process XLA:CPU compile hang: compile and run many distinct small bundle
problems in ONE process until a time limit, and dump every thread's stack if one stalls.

Run:  python -m benchmarks.hang_repro --minutes M --cache {none,shared,fresh} [--threads N]
          [--dispatch {async,sync}] [--tiny K] [--repeat R] [--stall-s T] [--out DIR] [--results FILE] [--label L]

Why: inside one long pytest process XLA:CPU's compiler has hung for good (the main thread in
backend_compile_and_load or executable.serialize, waiting on a futex, CPU time flat), and an
older `jaxcal simulate` hung when scenarios ran XLA computations from concurrent Python
threads. Neither reproduced on demand; this script is the on-demand attempt
(docs/guides/reliability.md records what it found).

Each iteration builds a problem whose shapes no earlier iteration used (tests/ba/synth.py's
`make_block` with its own n_img / n_pt), so every solve compiles anew, and cycles through the
options that reach different runtime paths: camera model, linear solver, robust loss,
covariance, execution "fused" or "stepped" (the stepped phase sets go through
`jaxcal.runtime.stored`, i.e. `executable.serialize` / `deserialize_and_load`, where the
persistent cache is on) and a vmapped Monte Carlo core (the old simulate pattern). Every
REVISIT-th iteration of a single-threaded run drops the in-process caches and solves an
earlier problem again, so the persistent cache and the stored phase sets are read back too.
After each solve --tiny small programs are compiled and run, for many more compiles a minute;
--repeat R runs each compiled solve R more times, for concurrent executions without compiles.

--cache none: no persistent cache (the test suite's setting); shared: JAXCAL_CACHE_DIR, or
~/.cache/jaxcal/hang-repro, kept between runs (a later run reads what an earlier one wrote);
fresh: an empty temporary folder for this run. --threads N runs N loops at once from Python
threads of this process (the known-bad pattern of the old simulate). --dispatch async is JAX's
default (pytest's, and the old simulate's); sync is what the jaxcal program sets.

The watchdog: if no iteration completes for --stall-s seconds, it writes the Python stacks of
every thread (faulthandler), `py-spy dump --native` where py-spy is installed, gdb's native
backtraces of every thread (`gdb -p <this pid> -batch -ex "thread apply all bt"`), each
thread's kernel wait channel and the process's CPU time over a short window (a hang has it
flat; a slow compile does not) into --out, records the stall (`hung` where the CPU time was
flat) and exits with status 3. Should a stuck thread hold the GIL (the watchdog thread then
cannot run), faulthandler's C watchdog still writes the Python stacks (python-stacks-late.txt).
Progress is one line per iteration. --results FILE appends this run's summary to FILE's
"runs" (benchmarks/results/hang-repro-<label>.json by default).
"""

from __future__ import annotations

import argparse
import datetime
import faulthandler
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

from jaxcal.runtime.threads import wait_channels

RESULTS = Path(__file__).resolve().parent / "results"
REVISIT = 5  # every REVISIT-th single-threaded iteration re-solves an earlier problem
MODELS = ("RADIAL", "SIMPLE_RADIAL", "OPENCV")
SOLVERS = ("dense_cholesky", "banded_cholesky", "pcg", "auto")
LOSSES = ("trivial", "cauchy")
KINDS = ("fused", "stepped", "stepped", "vmap")  # stepped twice: the serialising path
# CPU seconds per second below which a stalled process counts as stuck rather than slow (a
# compile keeps at least one core busy)
FLAT_CPU = 0.05


def spec(k: int) -> dict:
    """The k-th problem: a (n_img, n_pt) pair no other k uses, and options cycled by k."""
    return dict(k=k, n_img=4 + k % 7, n_pt=24 + k, model=MODELS[k % 3],
                linear_solver=SOLVERS[(k // 3) % 4], loss=LOSSES[(k // 2) % 2],
                covariance=bool(k % 2), kind=KINDS[k % 4])


def solve_spec(s: dict, repeat: int = 0) -> dict:
    """Build and solve problem `s`, then run the compiled solve `repeat` more times (no
    compile: concurrent executions, the pattern of the old simulate hang); returns the
    timings (s)."""
    import jax
    import numpy as np

    import jaxcal.ba as ba
    from tests.ba.synth import make_block

    t0 = time.perf_counter()
    _, start = make_block(seed=s["k"], n_img=s["n_img"], n_pt=s["n_pt"], model=s["model"])
    refine, gauge = ba.Refine(intrinsics="all"), ba.Gauge.first_pose_and_scale()
    if s["kind"] == "vmap":  # the Monte Carlo pattern: one core, a batch of noisy copies
        options = ba.SolveOptions(linear_solver=s["linear_solver"], loss=s["loss"],
                                  covariance=s["covariance"], max_steps=15)
        core = ba.make_core(start, refine, gauge, options)
        rng = np.random.default_rng(s["k"])
        copies = [start.replace(obs_pixels=start.obs_pixels
                                + 0.3 * rng.standard_normal(start.obs_pixels.shape))
                  for _ in range(16 if repeat else 3)]  # longer executions when repeating
        data, axes = core.batch(copies)
        batched = jax.jit(jax.vmap(core, in_axes=(axes,)))
        for _ in range(1 + repeat):
            out = jax.block_until_ready(batched(data))
        cost = float(np.max(np.asarray(out["final_cost"])))
        return dict(total_s=time.perf_counter() - t0, compile_s=None, cost=cost)
    options = ba.SolveOptions(linear_solver=s["linear_solver"], loss=s["loss"],
                              covariance=s["covariance"], max_steps=15, execution=s["kind"])
    r = ba.solve(start, refine=refine, gauge=gauge, options=options, throw=False)
    for _ in range(repeat):  # the in-process cache hits: the executables run again
        ba.solve(start, refine=refine, gauge=gauge, options=options, throw=False)
    return dict(total_s=time.perf_counter() - t0, compile_s=r.summary.compile_time_s,
                cost=float(r.summary.final_cost))


def tiny_compiles(k: int, n: int) -> float:
    """n small programs (a Cholesky, i.e. a LAPACK custom call, and a reduction), each a new
    function so each is traced and compiled anew: many more backend compiles per minute than
    the solves give; returns their seconds."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    t0 = time.perf_counter()
    for j in range(n):
        m = 3 + (k * n + j) % 125
        a = np.eye(m) * 2.0 + np.full((m, m), 0.01 / m)

        @jax.jit
        def f(a):
            c = jnp.linalg.cholesky(a)
            return jnp.sum(c * c, axis=0) + jnp.max(a)

        jax.block_until_ready(f(jnp.asarray(a)))
    return time.perf_counter() - t0


def drop_caches() -> None:
    """Forget this process's compiled solves and JAX's in-memory caches, so the next solve
    of a known problem reads the persistent cache / stored phase sets (single thread only:
    clearing JAX's caches under another thread's trace is not what is being tested)."""
    import jax

    from jaxcal.runtime import executables

    executables.clear()
    jax.clear_caches()


class Run:
    """Shared state of the loops and the watchdog."""

    def __init__(self, args, out: Path):
        self.args, self.out = args, out
        self.lock = threading.Lock()
        self.next_k = 0
        self.iterations: list[dict] = []
        self.errors: list[dict] = []
        self.last_progress = time.monotonic()
        self.t0 = time.monotonic()
        self.deadline = self.t0 + 60 * args.minutes
        self.in_flight: dict[str, dict] = {}  # thread name -> spec it is on
        self.hung: dict | None = None  # the watchdog's record of a stall
        self.dumping = False
        out.mkdir(parents=True, exist_ok=True)
        self.late_file = open(out / "python-stacks-late.txt", "w")  # open for the run
        self.arm_late_dump()

    def take(self) -> int:
        with self.lock:
            k, self.next_k = self.next_k, self.next_k + 1
            return k

    def loop(self) -> None:
        name = threading.current_thread().name
        n = 0
        while time.monotonic() < self.deadline and self.hung is None:
            n += 1
            single = self.args.threads == 1
            if single and n % REVISIT == 0 and self.next_k > REVISIT + len(KINDS):
                # the offset walks through KINDS: a fixed one would revisit one kind only
                k_old = self.next_k - REVISIT - 1 - (n // REVISIT) % len(KINDS)
                s = dict(spec(k_old), revisit=True)
                drop_caches()
            else:
                s = spec(self.take())
            self.in_flight[name] = s
            t = time.perf_counter()
            try:
                r = solve_spec(s, self.args.repeat)
                r["tiny_s"] = tiny_compiles(s["k"], self.args.tiny)
            except Exception as e:  # recorded, the hunt goes on
                r = dict(total_s=time.perf_counter() - t, error=f"{type(e).__name__}: {e}"[:300])
                self.errors.append(dict(s, thread=name, error=r["error"],
                                        traceback=traceback.format_exc()[-2000:]))
            self.in_flight.pop(name, None)
            with self.lock:
                self.last_progress = time.monotonic()
                self.arm_late_dump()
                rec = dict(s, thread=name, **r)
                self.iterations.append(rec)
                count = len(self.iterations)
            comp = "-" if r.get("compile_s") is None else f"{r['compile_s']:.1f}"
            print(f"[{name}] #{count} k={s['k']}{' (revisit)' if s.get('revisit') else ''} "
                  f"{s['n_img']}x{s['n_pt']} {s['model']} {s['kind']} {s['linear_solver']} "
                  f"{s['loss']} cov={int(s['covariance'])}: {r['total_s']:.1f} s "
                  f"(compile {comp} s) + {r.get('tiny_s', 0):.1f} s tiny, "
                  f"at {(time.monotonic() - self.t0) / 60:.1f} min"
                  f"{'  ERROR ' + r['error'] if 'error' in r else ''}", flush=True)

    def arm_late_dump(self) -> None:
        """faulthandler's own watchdog (a C thread) as a fallback: should a stuck thread hold
        the GIL, the watchdog thread below cannot run, but this still writes the Python stacks."""
        faulthandler.dump_traceback_later(1.5 * self.args.stall_s, file=self.late_file)

    def watchdog(self) -> None:
        while True:
            time.sleep(1.0)
            if time.monotonic() - self.last_progress > self.args.stall_s:
                self.dumping = True  # the run's end waits for the dump
                self.hung = dump_stacks(self.out, dict(self.in_flight),
                                        time.monotonic() - self.last_progress)
                self.dumping = False
                return


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def dump_stacks(out: Path, in_flight: dict, stalled_s: float) -> dict:
    """Write every stack the process has into `out`; returns what the summary records."""
    out.mkdir(parents=True, exist_ok=True)
    cpu0, w0 = _cpu_s(), time.monotonic()
    with open(out / "python-stacks.txt", "w") as f:
        faulthandler.dump_traceback(f, all_threads=True)
    (out / "wait-channels.txt").write_text("\n".join(wait_channels()) + "\n")
    pid = str(os.getpid())
    tools = {"py-spy-native.txt": [shutil.which("py-spy") or "", "dump", "--native", "--pid", pid],
             "native-stacks.txt": [shutil.which("gdb") or "/usr/bin/gdb", "-p", pid, "-batch",
                                   "-ex", "set pagination off", "-ex", "thread apply all bt"]}
    for fname, cmd in tools.items():
        if not cmd[0] or not Path(cmd[0]).exists():
            (out / fname).write_text(f"{cmd[0] or fname}: not installed\n")
            continue
        # straight into a file, not a pipe: both tools stop every thread of this process,
        # this one too, so nothing here would drain a pipe and a full one blocks the tool
        with open(out / fname, "w") as f:
            try:
                subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, timeout=180)
            except (OSError, subprocess.TimeoutExpired) as e:
                f.write(f"\n{cmd}: {e!r}\n")
    # gdb and py-spy stop the process while they read it: measure the CPU window after them
    cpu1, w1 = _cpu_s(), time.monotonic()
    time.sleep(10.0)
    cpu2, w2 = _cpu_s(), time.monotonic()
    cpu_rate = (cpu2 - cpu1) / (w2 - w1)
    return dict(stalled_s=round(stalled_s, 1), in_flight=list(in_flight.values()),
                cpu_s_per_s_after_stall=round(cpu_rate, 3), cpu_flat=cpu_rate < FLAT_CPU,
                dump_s=round(w1 - w0, 1), cpu_s_during_dump=round(cpu1 - cpu0, 2),
                files=sorted(p.name for p in out.iterdir()))


def _cache_dir(mode: str) -> str | None:
    if mode == "none":
        return None
    if mode == "fresh":
        return tempfile.mkdtemp(prefix="jaxcal-hang-repro-")
    env = os.environ.get("JAXCAL_CACHE_DIR", "")
    if env.strip().lower() not in ("", "none", "off"):
        return env
    return os.path.expanduser("~/.cache/jaxcal/hang-repro")


def _setup(args) -> str | None:
    """x64, dispatch and the persistent cache, before JAX's backend starts."""
    cache = _cache_dir(args.cache)
    os.environ["JAXCAL_CACHE_DIR"] = cache or "none"
    import jax

    from jaxcal.runtime.x64 import enable_x64_and_cache

    enable_x64_and_cache()  # what the jaxcal program sets: x64, sync dispatch, the cache
    if args.dispatch == "async":
        jax.config.update("jax_cpu_enable_async_dispatch", True)
    return cache


def _append(path: Path, summary: dict) -> None:
    d = json.loads(path.read_text()) if path.exists() else {
        "benchmark": "hang_repro", "command": "python -m benchmarks.hang_repro", "runs": []}
    d["runs"].append(summary)
    d["date"] = summary["date"]
    d["machine"] = summary["machine"]
    path.write_text(json.dumps(d, indent=1) + "\n")


def cli(argv=None) -> int:
    # not `main`: `python -m benchmarks` runs every module with a main(), and this is a
    # diagnostic that runs for minutes and may end in a hang, not a benchmark
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=8.0)
    ap.add_argument("--cache", choices=("none", "shared", "fresh"), default="shared")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--dispatch", choices=("async", "sync"), default="async")
    ap.add_argument("--repeat", type=int, default=0,
                    help="further runs of each compiled solve (executions, no compile)")
    ap.add_argument("--tiny", type=int, default=10,
                    help="small distinct programs compiled after each solve")
    ap.add_argument("--stall-s", type=float, default=120.0,
                    help="no iteration completing for this long counts as a hang")
    ap.add_argument("--out", type=Path, default=None,
                    help="where stack dumps go (default $OUT, else a temporary folder)")
    ap.add_argument("--results", type=Path, default=None)
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    if args.threads < 1:
        ap.error("--threads must be at least 1")
    out = args.out or Path(os.environ.get("OUT") or tempfile.mkdtemp(prefix="hang-repro-"))
    results = args.results or RESULTS / f"hang-repro-{args.label}.json"
    cache = _setup(args)
    import jax
    import jaxlib

    print(f"hang_repro: {args.threads} thread(s), cache {args.cache} ({cache}), dispatch "
          f"{args.dispatch}, {args.minutes} min, stall {args.stall_s} s, jax {jax.__version__}, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}, dumps to {out}", flush=True)
    run = Run(args, out)
    dog = threading.Thread(target=run.watchdog, name="watchdog", daemon=True)
    dog.start()
    loops = [threading.Thread(target=run.loop, name=f"t{i}", daemon=True)
             for i in range(args.threads)]
    for t in loops:
        t.start()
    while (any(t.is_alive() for t in loops) and run.hung is None) or run.dumping:
        time.sleep(0.5)
    faulthandler.cancel_dump_traceback_later()
    secs = [r["total_s"] for r in run.iterations]
    summary = dict(
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        label=args.label,
        config=dict(threads=args.threads, cache=args.cache, dispatch=args.dispatch, tiny=args.tiny,
                    repeat=args.repeat,
                    minutes=args.minutes, stall_s=args.stall_s,
                    xla_flags=os.environ.get("XLA_FLAGS", "")),
        machine=dict(platform=platform.platform(), cpu_count=os.cpu_count(),
                     jax=jax.__version__, jaxlib=jaxlib.__version__),
        minutes_run=round((time.monotonic() - run.t0) / 60, 2),
        iterations=len(run.iterations),
        revisits=sum(1 for r in run.iterations if r.get("revisit")),
        iterations_by_kind={k: sum(1 for r in run.iterations if r["kind"] == k) for k in set(KINDS)},
        errors=len(run.errors), first_errors=[e["error"] for e in run.errors[:3]],
        seconds_per_iteration=dict(median=round(sorted(secs)[len(secs) // 2], 2) if secs else None,
                                   max=round(max(secs), 2) if secs else None,
                                   total=round(sum(secs), 1)),
        stalled=run.hung is not None,
        hung=run.hung is not None and run.hung["cpu_flat"], hang=run.hung)
    out.mkdir(parents=True, exist_ok=True)
    (out / "iterations.json").write_text(json.dumps(run.iterations, indent=1) + "\n")
    if run.errors:
        (out / "errors.json").write_text(json.dumps(run.errors, indent=1) + "\n")
    _append(results, summary)
    print(json.dumps({k: v for k, v in summary.items() if k != "hang"}), flush=True)
    if run.hung is not None:
        what = "HUNG (CPU flat)" if run.hung["cpu_flat"] else "STALLED (CPU busy: slow, not stuck?)"
        print(f"{what}: stacks in {out}: {run.hung}", flush=True)
        sys.stdout.flush()
        os._exit(3)  # the stuck threads would keep an orderly exit waiting
    if args.cache == "fresh" and cache:
        shutil.rmtree(cache, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(cli())
