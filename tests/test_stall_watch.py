"""The stall watch (tests/stall_watch.py) against processes whose state is known: a sleeping
process is reported once, with its threads' wait channels and a backtrace section per tool;
a process whose child keeps a core busy is never reported."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from tests.stall_watch import StallWatch, cpu_seconds


def _poll_until(watch, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out = watch.poll()
        if out is not None:
            return out
        time.sleep(0.1)
    return None


def test_a_sleeping_process_gets_its_stacks_written_once(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        watch = StallWatch(proc.pid, tmp_path, "tests/*.py", stall_s=1.0)
        path = _poll_until(watch, 30.0)
        assert path is not None and path.parent == tmp_path and "tests___py" in path.name
        text = path.read_text()
        assert f"# process {proc.pid}" in text and "# gdb" in text and "# py-spy" in text
        assert " S " in text.splitlines()[1]  # the main thread: sleeping
        assert watch.poll() is None  # once only
    finally:
        proc.kill()
        proc.wait()
    assert cpu_seconds(proc.pid) is None


def test_a_process_whose_child_is_busy_is_not_a_stall(tmp_path):
    """A test waiting on the CLI in a child process: the child's CPU counts."""
    busy = "import time\nt = time.time()\nwhile time.time() - t < 20: pass"
    proc = subprocess.Popen([sys.executable, "-c",
                             f"import subprocess, sys; subprocess.run([sys.executable, '-c', {busy!r}])"],
                            start_new_session=True)
    try:
        # (a fifth of a core is enough not to be a stall: CI runs two groups beside it)
        watch = StallWatch(proc.pid, tmp_path, "parent", stall_s=5.0)
        assert _poll_until(watch, 10.0) is None
        assert not list(tmp_path.iterdir())
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the child too
        proc.wait()
