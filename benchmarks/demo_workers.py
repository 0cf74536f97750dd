"""`jaxcal demo --quick` with its scenarios in one process and in worker processes: wall and
CPU time, with a cold and a warm persistent compilation cache.

Run:  python -m benchmarks.demo_workers [--workers N ...] [--full] [--label L]

Each run is `python -m jaxcal demo --quick --workers N` in a fresh process, its output into a
temporary folder. "cold": JAXCAL_CACHE_DIR is a new empty folder; "warm": the same command
again on the cache the cold run of that N filled. CPU time is the command's user + system
time including its worker processes (their rusage, as `time` reports it). The serial run's
CPU time over the machine's cores is the floor any parallel run on this machine is held to:
the scenarios' work does not shrink when it is spread out, and a serial run that already
keeps more than one core busy (XLA compiles on its own threads) leaves less to gain.
Every run's report.json, less its timings, is compared with the first one's (the `--workers`
contract: the report is the same for any N). Writes benchmarks/results/demo-workers-<label>.json.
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

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]


def _run(workers: int, cache: Path, out: Path, full: bool) -> dict:
    """One demo process: wall and CPU seconds (itself and its waited-for children)."""
    env = {**os.environ, "JAXCAL_CACHE_DIR": str(cache)}
    cmd = [sys.executable, "-m", "jaxcal", "demo", "--workers", str(workers), "--out", str(out),
           "--overwrite"] + ([] if full else ["--quick"])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read()
    proc.stderr.close()
    return {"workers": workers, "exit": proc.returncode, "wall_s": wall,
            "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mb_largest_process": ru.ru_maxrss / 1024,
            "stderr_tail": err[-400:] if proc.returncode else ""}


def _untimed(x):
    """report.json without its timings (keys ending in _s), which differ from run to run."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if not k.endswith("_s")}
    return [_untimed(v) for v in x] if isinstance(x, list) else x


def _report(out: Path):
    path = out / "report.json"
    return _untimed(json.loads(path.read_text())) if path.exists() else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.demo_workers",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, os.cpu_count() or 1])
    ap.add_argument("--full", action="store_true", help="the full demo instead of --quick")
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    rows, first = [], None
    with tempfile.TemporaryDirectory(prefix="jaxcal-demo-bench-") as tmp:
        tmp = Path(tmp)
        for n in args.workers:
            cache = tmp / f"cache-{n}"
            cache.mkdir()
            for state in ("cold", "warm"):
                out = tmp / f"out-{n}-{state}"
                print(f"[demo_workers] --workers {n}, {state} cache ...", file=sys.stderr, flush=True)
                r = {**_run(n, cache, out, args.full), "cache": state}
                rep = _report(out)
                if first is None:
                    first = rep
                r["report_equal_to_first"] = rep is not None and rep == first
                print(f"[demo_workers]   wall {r['wall_s']:.1f} s, cpu {r['cpu_s']:.1f} s, "
                      f"exit {r['exit']}, report equal: {r['report_equal_to_first']}",
                      file=sys.stderr, flush=True)
                rows.append(r)
    cores = os.cpu_count() or 1
    summary = {}
    for state in ("cold", "warm"):
        serial = next((r for r in rows if r["workers"] == 1 and r["cache"] == state), None)
        if serial is None:
            continue
        floor = max(serial["cpu_s"] / cores, 0.0)
        summary[state] = {
            "serial_wall_s": serial["wall_s"], "serial_cpu_s": serial["cpu_s"],
            "serial_cores_busy": serial["cpu_s"] / serial["wall_s"],
            "floor_wall_s": floor, "floor_ratio": floor / serial["wall_s"],
            "ratio_vs_serial": {str(r["workers"]): r["wall_s"] / serial["wall_s"]
                                for r in rows if r["cache"] == state}}
    d = {"benchmark": "demo_workers",
         "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
         "command": "python -m benchmarks.demo_workers " + " ".join(
             argv if argv is not None else sys.argv[1:]),
         "demo": "full" if args.full else "quick", "cores": cores,
         "platform": platform.platform(), "python": platform.python_version(),
         "units": {"wall_s": "s", "cpu_s": "s (user + system, with worker processes)"},
         "rows": rows, "summary": summary}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"demo-workers-{args.label}.json"
    path.write_text(json.dumps(d, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"wrote {path}")
    return 0 if all(r["exit"] == 0 and r["report_equal_to_first"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
