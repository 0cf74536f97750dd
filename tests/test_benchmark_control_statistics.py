"""benchmarks/control_statistics.py runs end to end (`--trials 2 --quick`, in a fresh
interpreter, into a temporary folder) and writes the results JSON it documents: every target
row measured, every metric with a unit, a better-direction and a tolerance. Two trials say
nothing about the figures themselves; the committed results files hold those."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow  # a benchmark (STYLE 9): about a minute on 2 cores, compiles included


def test_quick_run_writes_every_target(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "benchmarks.control_statistics", "--trials", "2",
                           "--quick", "--label", "smoke", "--out-dir", str(tmp_path)],
                          capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert proc.returncode == 0, f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    res = json.loads((tmp_path / "control-statistics-smoke.json").read_text())
    assert res["quick"] and res["dtype"] == "float64" and res["block"]["n_img"] > 0
    # one configuration: six groups' components, three check axes
    (cfg,) = res["variance_components"]
    assert set(cfg["vce"]) == {"tie", "marker", "gcp_xy", "gcp_z", "position_xy", "position_z"}
    assert cfg["trials"] == 2 and len(cfg["check"]["realised_rms_m"]) == 3
    for kind in ("marker", "gcp"):
        assert res["snooping"][kind]["trials"] == 2
        assert 0.0 <= res["snooping"][kind]["detection_rate"] <= 1.0
    lm = res["lm_steps"]
    assert lm["max_single_solve"] >= 1 and lm["max_old"] >= 1
    assert all(set(m) >= {"value", "unit", "better", "tolerance"} for m in res["metrics"].values())
    assert res["targets_total"] == sum(r["pass"] is not None for r in res["summary"])
    assert "| measurement | measured | target | pass |" in proc.stdout
