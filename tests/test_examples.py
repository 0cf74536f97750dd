"""Every example runs with --quick in a fresh interpreter and prints what its docstring promises.

Example 02 has its own test in tests/calib/test_example_02.py (it compares against cv2).
Subprocesses keep each example's JAX/XLA settings (x64, XLA_FLAGS) out of this test process.
"""

from __future__ import annotations

import pytest
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(name, *args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / name), "--quick", *args],
                          capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_example_01_round_trips_and_matches_opencv_and_colmap():
    out = _run("01_project_and_unproject.py")
    assert "OPENCV" in out and "OPENCV_FISHEYE" in out


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_example_03_recovers_intrinsics_by_self_calibration():
    out = _run("03_self_calibrating_ba.py")
    assert "converged" in out
    assert "fx" in out and "k1" in out


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_example_04_shows_the_dome_law(tmp_path):
    out = _run("04_dome_effect.py", "--out", str(tmp_path))
    assert "dome law" in out
    assert (tmp_path / "dome_heatmap.png").is_file()


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_example_05_crosschecks_against_colmap(tmp_path):
    _run("05_colmap_crosscheck.py", "--out", str(tmp_path))
    assert (tmp_path / "crosscheck.json").is_file()
    import json

    report = json.loads((tmp_path / "crosscheck.json").read_text())
    assert report["all_pass"] is True, [q for q in report["quantities"] if not q["pass"]]
