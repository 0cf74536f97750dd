"""adjust's report notes: weakly determined points are flagged (by distance from the block), and
summary.txt holds the adjusted intrinsics with their sigmas."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxcal.workflows.adjust import weak_points
from jaxcal.cli import main as cli

BLOCK = Path(__file__).resolve().parent / "data" / "bal" / "synthetic-10.txt"


def test_weak_points_flags_only_the_far_ones():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 3)) * 3.0
    assert weak_points(X) is None
    X[[5, 17]] = [[2e6, 0, 0], [0, -5e5, 1e5]]
    w = weak_points(X)
    assert w["count"] == 2 and w["indices"] == [5, 17]
    assert w["max_distance"] > 1e6 and w["median_distance"] < 10


def test_summary_lists_the_adjusted_intrinsics_with_sigmas(tmp_path):
    out = tmp_path / "o"
    assert cli(["adjust", str(BLOCK), "--out", str(out), "--quiet"]) == 0
    text = (out / "summary.txt").read_text()
    assert "Adjusted intrinsics, group 0" in text
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("f "))
    assert "+-" in line and "n/a" not in line
