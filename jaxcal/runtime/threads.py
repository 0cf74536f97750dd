"""What a process's threads are waiting on, from /proc (Linux): for hang reports
(`benchmarks/hang_repro.py` on its own process, `tests/stall_watch.py` on a test group's)."""

from __future__ import annotations

from pathlib import Path


def wait_channels(pid: int | str = "self") -> list[str]:
    """'tid name state wchan' per thread of process pid (futex_wait_queue: a futex wait);
    empty where /proc is not there."""
    rows = []
    tasks = Path(f"/proc/{pid}/task")
    for task in sorted(tasks.iterdir(), key=lambda p: int(p.name)) if tasks.exists() else []:
        try:
            comm = (task / "comm").read_text().strip()
            state = (task / "stat").read_text().rsplit(")", 1)[1].split()[0]
            wchan = (task / "wchan").read_text().strip() if (task / "wchan").exists() else "?"
        except OSError:
            continue
        rows.append(f"{task.name} {comm} {state} {wchan}")
    return rows
