"""`StallWatch`: the native stacks of a test group that stops using CPU, for `tests.run_all`.

The in-process compile hang the suite runs around (docs/guides/reliability.md) showed as a
pytest process whose CPU time went flat: every thread waiting, none working. A slow compile
or test keeps a core busy, so CPU time, not wall time, tells the two apart. When a group's
process has used less than FLAT_CPU_S of CPU in `stall_s` seconds (JAXCAL_TEST_STALL_S,
default STALL_S), the watch writes what every thread is waiting on: each thread's kernel wait
channel from /proc, gdb's native and Python backtraces of every thread and, where
py-spy is installed, `py-spy dump --native`. `tests.run_all` prints the file whole, so it
survives in the CI log of a run that then hangs for good. The group is left running: the
watch observes, it never kills.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

from jaxcal.runtime.threads import wait_channels

STALL_S = float(os.environ.get("JAXCAL_TEST_STALL_S", "600"))
FLAT_CPU_S = 1.0  # CPU seconds within stall_s below which a process counts as stalled


def _stat(pid) -> list[str] | None:
    """/proc/pid/stat's fields from the state on (field 3), or None."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def cpu_seconds(pid: int) -> float | None:
    """CPU time (s, user + system) of process pid and its descendants: every thread, the
    children it has reaped, and those still running (a test that runs the CLI in a child
    process is busy, not stalled). None once pid is gone."""
    root = _stat(pid)
    if root is None:
        return None
    ticks = sum(int(x) for x in root[11:15])  # utime, stime, cutime, cstime
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (f := _stat(d.name)) is not None:
            kids.setdefault(int(f[1]), []).append(int(d.name))
    todo = list(kids.get(pid, []))
    while todo:
        c = todo.pop()
        f = _stat(c)
        if f is not None:
            ticks += int(f[11]) + int(f[12])
        todo += kids.get(c, [])
    return ticks / os.sysconf("SC_CLK_TCK")


def dump_native_stacks(pid: int, path: Path, timeout_s: float = 120.0) -> Path:
    """Write pid's wait channels, gdb's backtraces and py-spy's native dump into `path`."""
    with open(path, "w") as f:
        f.write(f"# process {pid}: thread wait channels (tid name state wchan)\n")
        f.write("\n".join(wait_channels(pid)) + "\n")
        # (the interpreter's gdb extension, where it ships one, adds each thread's Python
        # frames: py-bt)
        tools = [("gdb", ["-iex", "set auto-load safe-path /", "-p", str(pid), "-batch",
                          "-ex", "set pagination off", "-ex", "thread apply all bt",
                          "-ex", "thread apply all py-bt"]),
                 ("py-spy", ["dump", "--native", "--pid", str(pid)])]
        for tool, args in tools:
            exe = shutil.which(tool)
            f.write(f"\n# {tool} {' '.join(args)}\n")
            f.flush()
            if exe is None:
                f.write(f"{tool}: not installed\n")
                continue
            try:  # straight into the file: the tool stops the process while it reads it
                subprocess.run([exe, *args], stdout=f, stderr=subprocess.STDOUT,
                               timeout=timeout_s)
            except (OSError, subprocess.TimeoutExpired) as e:
                f.write(f"\n{tool}: {e!r}\n")
            f.flush()
    return path


class StallWatch:
    """Watch process pid (module docstring): `poll()` returns the stacks file the first time
    the process has been flat for stall_s seconds, else None."""

    def __init__(self, pid: int, out_dir: Path, name: str, stall_s: float = STALL_S):
        self.pid, self.out_dir, self.name, self.stall_s = pid, Path(out_dir), name, stall_s
        self.mark_t, self.mark_cpu = time.monotonic(), cpu_seconds(pid) or 0.0
        self.dumped = False
        self.next_t = 0.0

    def poll(self) -> Path | None:
        now = time.monotonic()
        if self.dumped or now < self.next_t:  # (reading /proc's process table costs a little)
            return None
        self.next_t = now + min(5.0, self.stall_s / 10)
        cpu = cpu_seconds(self.pid)
        if cpu is None:
            return None
        if cpu - self.mark_cpu > FLAT_CPU_S:
            self.mark_t, self.mark_cpu = now, cpu
            return None
        if now - self.mark_t < self.stall_s:
            return None
        self.dumped = True
        self.out_dir.mkdir(parents=True, exist_ok=True)
        safe = "".join(c if c.isalnum() else "_" for c in self.name)
        return dump_native_stacks(self.pid, self.out_dir / f"stall-{safe}-{self.pid}.txt")
