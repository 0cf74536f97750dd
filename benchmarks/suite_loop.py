"""Test folders run again and again, each run in one pytest process: does any run hang or
crash? (The reliability issue's "consecutive runs of the compile-heavy test folders".)

Run:  python benchmarks/suite_loop.py [--runs N] [--label L] [FOLDER ...]
      (default folders tests/ba tests/design; from the repository root)

Each run is `python -m pytest -q -p no:cacheprovider FOLDER...` in a fresh process, watched by
`tests.stall_watch.StallWatch` (a stall prints every thread's stacks into the run's log and
counts as a failure of that run). Records per run the exit status, the wall time, the counts
pytest printed and whether a stall was seen, into benchmarks/results/suite-loop-<label>.json
after every run (so a stopped loop keeps the runs it finished). Not run by
`python -m benchmarks` (no `main`): it takes as long as its runs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _one(folders: list[str], log: Path) -> dict:
    from tests.stall_watch import StallWatch

    t0 = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                 *folders], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        watch = StallWatch(proc.pid, log.parent, log.stem)
        stalls = []
        while proc.poll() is None:
            time.sleep(1.0)
            s = watch.poll()
            if s is not None:
                stalls.append(str(s))
    text = log.read_text(errors="replace")
    summary = re.findall(r"^=*\s*(\d+ (?:passed|failed).*?) in [0-9.]+s", text, re.M)
    return {"exit": proc.returncode, "wall_s": time.perf_counter() - t0, "stalls": stalls,
            "pytest_summary": summary[-1] if summary else None,
            "log_tail": "" if proc.returncode == 0 else text[-1500:]}


def run(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/suite_loop.py")
    ap.add_argument("folders", nargs="*", default=["tests/ba", "tests/design"])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    out = RESULTS / f"suite-loop-{args.label}.json"
    d = {"benchmark": "suite_loop",
         "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
         "command": "python benchmarks/suite_loop.py " + " ".join(
             argv if argv is not None else sys.argv[1:]),
         "folders": args.folders, "platform": platform.platform(), "runs": []}
    with tempfile.TemporaryDirectory(prefix="jaxcal-suite-loop-") as tmp:
        for i in range(args.runs):
            r = _one(args.folders, Path(tmp) / f"run-{i + 1}.log")
            d["runs"].append(r)
            ok = r["exit"] == 0 and not r["stalls"]
            print(f"run {i + 1}/{args.runs}: exit {r['exit']}, {r['wall_s']:.0f} s, "
                  f"{r['pytest_summary']}{'' if ok else ', FAILED'}", flush=True)
            d["passed_runs"] = sum(x["exit"] == 0 and not x["stalls"] for x in d["runs"])
            RESULTS.mkdir(exist_ok=True)
            out.write_text(json.dumps(d, indent=2) + "\n")
    print(f"wrote {out}")
    return 0 if d["passed_runs"] == args.runs else 1


if __name__ == "__main__":
    sys.exit(run())
