"""The test suite, one pytest process per test folder (and one for the files at tests/'s top),
two processes at a time.

Why several processes: the folders share no state, so two run at once (JAXCAL_TEST_JOBS,
default min(2, CPU count)), which on a 2-core machine finishes the suite sooner than one
process. The suite also passes in one process (`python -m pytest tests`): the in-process
compile failures of earlier runs were the process reaching the kernel's memory-map limit
with every compiled solver kept, which `jaxcal.runtime.executables` now prevents
(docs/guides/reliability.md). A group's output is printed whole when it ends; the slowest
groups start first (SECONDS: their wall time beside another group on the 2-core CI machine;
only the order depends on it). A group whose process stops using CPU gets every thread's
native stack printed (`tests.stall_watch`), so a hang in CI leaves its cause in the log.

Usage: python -m tests.run_all [pytest args...]  (e.g. -m slow); exit status 1 if any failed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.stall_watch import FLAT_CPU_S, StallWatch

HERE = Path(__file__).resolve().parent
# wall time (s) of each group beside another on the 2-core CI machine: the start order
SECONDS = {"ba": 354, "block": 210, "tests/*.py": 191, "sim": 156, "camera": 119, "rig": 110,
           "turntable": 90, "design": 88, "calib": 64, "io": 51, "handeye": 39, "geometry": 29,
           "sweep": 27, "report": 8}


def groups() -> list[list[str]]:
    dirs = sorted(p for p in HERE.iterdir() if p.is_dir() and any(p.rglob("test_*.py"))
                  and p.name not in ("data", "reference", "__pycache__"))
    top = sorted(str(p) for p in HERE.glob("test_*.py"))
    return [[str(d)] for d in dirs] + ([top] if top else [])


def _name(g: list[str]) -> str:
    return ", ".join(Path(p).name for p in g) if len(g) < 4 else "tests/*.py"


def main(argv: list[str]) -> int:
    jobs = max(1, int(os.environ.get("JAXCAL_TEST_JOBS", min(2, os.cpu_count() or 1))))
    pending = sorted(groups(), key=lambda g: -SECONDS.get(_name(g), 30))
    running, failed = [], []
    watches: dict[int, StallWatch] = {}  # pid -> its group's stall watch (tests.stall_watch)
    stall_dir = Path(tempfile.gettempdir()) / f"jaxcal-test-stalls-{os.getpid()}"
    t_all = time.monotonic()
    try:
        while pending or running:
            while pending and len(running) < jobs:
                g = pending.pop(0)
                log = tempfile.TemporaryFile("w+")
                proc = subprocess.Popen([sys.executable, "-m", "pytest", "-q", *argv, *g],
                                        stdout=log, stderr=subprocess.STDOUT)
                print(f"-- {_name(g)}: started", flush=True)
                running.append((_name(g), proc, log, time.monotonic()))
                watches[proc.pid] = StallWatch(proc.pid, stall_dir, _name(g))
            time.sleep(0.2)
            for name, proc, _, _ in running:
                stacks = watches[proc.pid].poll()
                if stacks is not None:  # printed whole: it outlives the machine in CI's log
                    print(f"-- {name}: under {FLAT_CPU_S:.0f} s of CPU in "
                          f"{watches[proc.pid].stall_s:.0f} s; every thread's stack "
                          f"({stacks}):", flush=True)
                    print(stacks.read_text(), flush=True)
            for item in [r for r in running if r[1].poll() is not None]:
                running.remove(item)
                name, proc, log, t0 = item
                log.seek(0)
                print(f"== {name}", flush=True)
                sys.stdout.write(log.read())
                log.close()
                print(f"== {name}: exit {proc.returncode}, {time.monotonic() - t0:.0f} s",
                      flush=True)
                # 5: nothing collected (e.g. -m slow in a folder without slow tests)
                if proc.returncode not in (0, 5):
                    failed.append((name, proc.returncode))
    except KeyboardInterrupt:
        for _, proc, _, _ in running:
            proc.terminate()
        print("interrupted", flush=True)
        return 130
    for name, rc in failed:
        print(f"FAILED group {name} (exit {rc})", flush=True)
    print(f"all groups: {time.monotonic() - t_all:.0f} s, {jobs} at a time", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
