"""Compile memory of XLA:CPU: what the Ladybug-49 peak-RSS target of issue 10 runs into.

Run:  python -m benchmarks.compile_memory [--kernels 10 40 120] [--no-ladybug] [--label L]

Every measurement runs in a fresh process (its VmHWM is its own peak), once with XLA:CPU's
default (MLIR) fusion emitters and once with ``--xla_cpu_use_fusion_emitters=false`` (the
legacy emitters):
* synthetic: one jitted function of N independent groups (an elementwise fusion, a scatter-add
  and a reduction each, different constants so nothing is shared); reports the process's RSS
  before the compile, its peak during it, the compile time and the fusions in the compiled HLO
  (``Compiled.as_text()``). The peak's growth per fusion is the compiler's memory per kernel.
* ladybug: the Ladybug-49 solve of benchmarks/bal.py (needs ../shared/data/bal; says so and
  skips when missing): peak RSS, compile and solve time with each emitter. Since 2026-12-24
  this is the host-stepped solve (jaxcal/ba/stepped.py: an executable per phase of a step),
  with JAX's default asynchronous dispatch; compile-memory-2026-12-24.json was measured on the
  one-executable loop before it.

Findings on the 2-core CPU machine, jax/jaxlib 0.10.2 (benchmarks/results/compile-memory-*.json):
the default emitters hold ~0.4-1.1 MB per kernel until the compile ends (live memory), so the
peak grows with the number of kernels in the program; the legacy emitters need a fraction of it but
expand every scatter into a serial while loop, which doubles the Ladybug solve time.
Writes benchmarks/results/compile-memory-<label>.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
LADYBUG = HERE.parents[1] / "shared" / "data" / "bal" / "problem-49-7776-pre.txt.bz2"
LEGACY = "--xla_cpu_use_fusion_emitters=false"
EMITTERS = {"default": "", "legacy": LEGACY}


def _vm_mb(key: str) -> float:
    """VmHWM (peak) or VmRSS (now) of this process, MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _synthetic(n: int) -> dict:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    m, size = 4096, 512

    def program(x, idx):
        total = jnp.zeros((), x.dtype)
        for i in range(n):
            y = jnp.sin(x * (i + 1.0)) * jnp.cos(x + 0.1 * i)
            s = jnp.zeros(size, x.dtype).at[idx].add(y)
            total = total + jnp.sum(s * (i + 2.0))
        return total

    x = jnp.linspace(0.0, 1.0, m)
    idx = jnp.arange(m) % size
    jnp.zeros(1).block_until_ready()  # the backend, before the compile is measured
    before = _vm_mb("VmRSS")
    lowered = jax.jit(program).lower(x, idx)
    t0 = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t0
    fusions = sum(" fusion(" in line for line in compiled.as_text().splitlines())
    value = float(compiled(x, idx))
    return dict(rss_before_mb=before, peak_mb=_vm_mb("VmHWM"), compile_s=compile_s,
                fusions=fusions, value=value)


def _ladybug() -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxcal.ba as ba
    from jaxcal.io.bal import read_bal

    problem = read_bal(LADYBUG, points_behind="drop")
    before = _vm_mb("VmRSS")
    options = ba.SolveOptions(loss="trivial", max_steps=100, ftol=1e-6, covariance=False)
    result = ba.solve(problem, refine=ba.Refine(intrinsics="all"), gauge=ba.Gauge.free(),
                      options=options, throw=False)
    s = result.summary
    return dict(rss_before_mb=before, peak_mb=_vm_mb("VmHWM"), compile_s=float(s.compile_time_s),
                solve_s=float(s.solve_time_s), final_cost=float(s.final_cost),
                iterations=int(s.iterations), termination=str(s.termination))


def _run_worker(what: str, emitter: str, timeout: float = 600.0) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + EMITTERS[emitter]).strip()
    cmd = [sys.executable, "-m", "benchmarks.compile_memory", "--worker", what]
    try:
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout,
                           cwd=HERE.parent)
    except subprocess.TimeoutExpired:
        return dict(error=f"timed out after {timeout:.0f} s")
    if p.returncode != 0:
        return dict(error=(p.stderr.strip().splitlines() or ["exit %d" % p.returncode])[-1])
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.compile_memory",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--kernels", nargs="+", type=int, default=[10, 40, 120],
                    help="groups of the synthetic program (one scatter and ~2 fusions each)")
    ap.add_argument("--no-ladybug", action="store_true", help="skip the Ladybug-49 solve")
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        out = _ladybug() if args.worker == "ladybug" else _synthetic(int(args.worker))
        print(json.dumps(out))
        return 0

    rows = []
    cases = [str(n) for n in args.kernels]
    if not args.no_ladybug:
        if LADYBUG.exists():
            cases.append("ladybug")
        else:
            print(f"[compile_memory] {LADYBUG} is missing (../shared/data/bal): Ladybug skipped")
    for case in cases:
        for emitter in EMITTERS:
            print(f"[compile_memory] {case} / {emitter} emitters ...", flush=True)
            rows.append(dict(case=case, emitters=emitter, **_run_worker(case, emitter)))

    import jax

    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"compile-memory-{args.label}.json"
    path.write_text(json.dumps(dict(jax=jax.__version__, cpu_count=os.cpu_count(), rows=rows),
                               indent=1))
    print("| case | emitters | fusions | RSS before compile MB | peak RSS MB | growth MB "
          "| compile s | solve s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['case']} | {r['emitters']} | error: {r['error']} | | | | | |")
            continue
        growth = r["peak_mb"] - r["rss_before_mb"]
        solve = f"{r['solve_s']:.2f}" if "solve_s" in r else "—"
        print(f"| {r['case']} | {r['emitters']} | {r.get('fusions', '—')} | {r['rss_before_mb']:.0f} "
              f"| {r['peak_mb']:.0f} | {growth:.0f} | {r['compile_s']:.2f} | {solve} |")
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
