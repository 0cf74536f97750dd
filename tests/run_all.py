"""The test suite, one pytest process per test folder (and one for the files at tests/'s top).

Why: inside one long process, XLA:CPU's compiler hung for good three times on this machine
(jax 0.10.2, OpenCV 5.1; py-spy: the main thread in backend_compile_and_load or
executable.serialize, waiting on a futex; CPU time flat), each time in a different test that
passes in seconds on its own or after its neighbours. Some earlier test leaves XLA in a state
where a later compile never returns; until that is found, folders run in fresh processes.

Usage: python -m tests.run_all [pytest args...]  (e.g. -m slow); exit status 1 if any failed.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def groups() -> list[list[str]]:
    dirs = sorted(p for p in HERE.iterdir() if p.is_dir() and any(p.rglob("test_*.py"))
                  and p.name not in ("data", "reference", "__pycache__"))
    top = sorted(str(p) for p in HERE.glob("test_*.py"))
    return [[str(d)] for d in dirs] + ([top] if top else [])


def main(argv: list[str]) -> int:
    failed = []
    for g in groups():
        name = ", ".join(Path(p).name for p in g) if len(g) < 4 else "tests/*.py"
        print(f"== {name}", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call([sys.executable, "-m", "pytest", "-q", *argv, *g])
        print(f"== {name}: exit {rc}, {time.monotonic() - t0:.0f} s", flush=True)
        if rc not in (0, 5):  # 5: nothing collected (e.g. -m slow in a folder without slow tests)
            failed.append((name, rc))
    for name, rc in failed:
        print(f"FAILED group {name} (exit {rc})", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
