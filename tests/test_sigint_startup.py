"""Ctrl-C from the first instant: `python -m jaxcal demo` interrupted at several moments after
start (during the interpreter's start, the imports of jax and the package, the compiles and the
solves) exits with code 130 and one line, no traceback, and leaves nothing written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

DELAYS_S = (0.2, 0.5, 1.0, 2.0, 3.0, 5.0)


@pytest.mark.parametrize("delay", DELAYS_S)
def test_sigint_at_any_moment_gives_exit_130_one_line_and_no_output(delay, tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, JAXCAL_CACHE_DIR="none")
    proc = subprocess.Popen([sys.executable, "-m", "jaxcal", "demo", "--quick", "--out", str(out)],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(delay)
    if proc.poll() is not None:  # (cannot happen: the demo takes far longer)
        pytest.fail(f"the demo ended before the signal: {proc.returncode}")
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("still running 30 s after SIGINT")
    waited = time.monotonic() - sent
    err = err.decode()
    assert proc.returncode == 130, (proc.returncode, err)
    assert err.strip().splitlines() == ["jaxcal demo: interrupted"], err
    assert waited < 10, waited
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "nothing may be written"
