"""Ctrl-C: `jaxcal` answers SIGINT with exit code 130 and one stderr line `jaxcal <command>:
interrupted` (no traceback, no segfault), promptly even during XLA's compile, and leaves --out
as it was (absent, or the previous result untouched: outputs are built aside and swapped in).

Subprocesses with a fresh compilation cache, so the signal lands in the trace/compile (where it
used to print a 30-line traceback and, 1 time in 5 here, segfault while the interpreter was
torn down under XLA's threads)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

BAL = Path(__file__).resolve().parent / "data" / "bal" / "synthetic-10.txt"


def _interrupt(argv, wait_for: str, delay_s: float, tmp: Path):
    env = dict(os.environ, JAXCAL_CACHE_DIR=str(tmp / "cache"), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "jaxcal", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        for line in proc.stdout:
            if wait_for in line:
                break
        time.sleep(delay_s)
        t0 = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        return proc.returncode, err, time.perf_counter() - t0
    finally:
        if proc.poll() is None:
            proc.kill()


def _listing(path: Path) -> dict:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("delay_s", [0.0, 1.5])
def test_ctrl_c_during_adjust_leaves_the_old_result_intact(tmp_path, delay_s):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text('{"old": true}\n')
    (out / "adjusted.txt").write_text("the previous adjustment\n")
    before = _listing(out)
    rc, err, took = _interrupt(["adjust", str(BAL), "--out", str(out), "--overwrite"], "compiling the solver",
                               delay_s, tmp_path)
    assert rc == 130, err
    assert err == "jaxcal adjust: interrupted\n"
    assert took < 5.0  # not after the compile: the watchdog answers within its 1 s grace
    assert _listing(out) == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["out"]  # no temp folder left


def test_ctrl_c_during_demo_leaves_no_out(tmp_path):
    out = tmp_path / "demo"
    rc, err, took = _interrupt(["demo", "--quick", "--out", str(out)], "scenarios", 1.0, tmp_path)
    assert rc == 130, err
    assert err == "jaxcal demo: interrupted\n"
    assert took < 5.0
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name != "cache"] == []
