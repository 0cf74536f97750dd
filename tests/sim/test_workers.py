"""Scenario groups in worker processes (`run_suite(..., workers=N)`, `--workers N`): the same
report as the serial run, bit for bit, and Ctrl-C ends the command and every worker at once.

Both run in fresh interpreters, as the `jaxcal` program does: the workers are spawned
processes, and the compiles go to a persistent cache of the test's own.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jaxcal.runtime.compile import FAST_COMPILE_FLAGS

ROOT = Path(__file__).resolve().parents[2]

# 2 blocks x 2 scenarios; the Monte Carlo scenarios reuse their block's compiled solve
SCRIPT = """
import json, sys
from jaxcal.runtime.x64 import enable_x64_and_cache
from jaxcal.sim import BlockDesign, NoiseSpec, Scenario
from jaxcal.sim.dome import Suite, run_suite


def strip(x):  # timings differ from run to run; every other number must not
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if not k.endswith("_s")}
    return [strip(v) for v in x] if isinstance(x, list) else x


def main():
    enable_x64_and_cache()
    d = BlockDesign(width_m=80.0, length_m=80.0, height_m=80.0, num_tie_points=80, check_per_side=3)
    noise = NoiseSpec(sigma_px=0.5, position_sigma_m=3.0)
    scen = []
    for tag, design in (("nadir", d), ("obliques", d.replace(oblique_every=3))):
        scen += [Scenario(f"{tag}_self", design=design, noise=noise, trials=2, mc_method="loop"),
                 Scenario(f"{tag}_truth", design=design, noise=noise, calibration="truth_fixed")]
    for workers in map(int, sys.argv[2:]):
        out = run_suite(Suite("two blocks", tuple(scen)), workers=workers)
        res = {"report": strip(out["report"]),
               "check_errors": [r.check_errors.tolist() for r in out["results"]]}
        with open(f"{sys.argv[1]}/workers{workers}.json", "w") as f:
            json.dump(res, f)  # floats as repr: equal text is equal bits


if __name__ == "__main__":  # spawned workers import this module again
    main()
"""


def _env(cache: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT), JAXCAL_CACHE_DIR=str(cache), MPLBACKEND="Agg",
                XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE_FLAGS}".strip())


def test_two_workers_give_the_serial_report_bit_for_bit(tmp_path):
    script = tmp_path / "suite.py"
    script.write_text(SCRIPT)
    # workers first: they compile concurrently into the shared cache, the serial run reads it
    proc = subprocess.run([sys.executable, str(script), str(tmp_path), "2", "1"], capture_output=True,
                          text=True, timeout=240, env=_env(tmp_path / "cache"), cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    parallel = json.loads((tmp_path / "workers2.json").read_text())
    serial = json.loads((tmp_path / "workers1.json").read_text())
    assert [s["name"] for s in parallel["report"]["scenarios"]] == [
        "nadir_self", "nadir_truth", "obliques_self", "obliques_truth"]
    assert parallel["report"]["solver_compiles"] == serial["report"]["solver_compiles"]
    for a, b in zip(parallel["report"]["scenarios"], serial["report"]["scenarios"]):
        assert a == b, a["name"]
    assert parallel == serial


TOML = """
title = "two blocks"
[defaults]
trials = 2
mc_method = "loop"
[defaults.block]
width_m = 80.0
length_m = 80.0
height_m = 80.0
num_tie_points = 80
check_per_side = 3
[[scenario]]
name = "nadir"
[[scenario]]
name = "obliques"
[scenario.block]
oblique_every = 3
"""


def _live_group_members(pgid: int) -> list[int]:
    """Processes of group `pgid` that are not zombies (Linux /proc)."""
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            live.append(int(stat.parent.name))
    return live


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("to", ["terminal", "parent"])
def test_ctrl_c_ends_the_command_and_every_worker_at_once(tmp_path, to):
    """"terminal": SIGINT to the whole process group (what Ctrl-C does); "parent": to the
    command alone, which then ends its workers."""
    config = tmp_path / "s.toml"
    config.write_text(TOML)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "jaxcal", "simulate", "--config", str(config), "--out",
                             str(out), "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=_env(tmp_path / "cache"), cwd=ROOT, start_new_session=True)
    try:
        deadline, seen = time.monotonic() + 60, b""
        while seen.count(b": running") < 2:  # both workers have started a scenario (compiling)
            assert time.monotonic() < deadline and proc.poll() is None, seen.decode()
            if select.select([proc.stdout], [], [], 0.5)[0]:
                seen += os.read(proc.stdout.fileno(), 4096)
        time.sleep(1.0)
        t0 = time.monotonic()
        if to == "terminal":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=10)
        exit_s = time.monotonic() - t0
        while _live_group_members(proc.pid) and time.monotonic() - t0 < 10:
            time.sleep(0.05)
        gone_s = time.monotonic() - t0
        stderr = proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    print(f"SIGINT to the {to}: exit after {exit_s:.2f} s, every worker gone after {gone_s:.2f} s")
    assert rc == 130, stderr
    assert stderr == "jaxcal simulate: interrupted\n"
    assert not _live_group_members(proc.pid)
    # 1 s on a quiet machine; the margin is for a loaded one
    assert exit_s < 2.0 and gone_s < 2.0, (exit_s, gone_s)
    assert not out.exists() and not list(tmp_path.glob(".out*")), list(tmp_path.iterdir())


@pytest.mark.parametrize("command", [["demo", "--quick"], ["simulate", "--config", "s.toml"]])
def test_workers_below_one_is_refused_in_one_line(tmp_path, capsys, command):
    from jaxcal.cli import main

    (tmp_path / "s.toml").write_text(TOML)
    argv = [tmp_path / a if a.endswith(".toml") else a for a in command]
    assert main([str(a) for a in argv] + ["--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err == f"jaxcal {command[0]}: error: --workers must be >= 1, got 0.\n"
    assert not (tmp_path / "out").exists()
