"""ruff (configured in pyproject.toml, [tool.ruff]) finds nothing in the code: CI runs only
pytest, so the lint runs as a test."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    pytest.importorskip("ruff")
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "jaxcal", "tests",
                           "benchmarks", "examples"], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"ruff check reports:\n{proc.stdout}{proc.stderr}"
