"""The documentation builds without a warning, and the generated benchmarks page is current.

`mkdocs build --strict` fails on any warning: a broken link, a page missing from the nav, a
docstring the API reference cannot render. It runs in a subprocess into a temporary folder so
the site never lands in the repository.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_mkdocs_build_strict_has_no_warnings(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                           "--site-dir", str(tmp_path / "site")], cwd=REPO, capture_output=True,
                          text=True, timeout=300, env=env)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{log[-5000:]}"
    assert "WARNING" not in log, log[-5000:]
    assert (tmp_path / "site" / "reference" / "camera" / "index.html").is_file()


def test_benchmarks_page_equals_a_fresh_generation():
    from benchmarks import make_docs

    committed = (REPO / "docs" / "benchmarks.md").read_text()
    assert committed == make_docs.render(), (
        "docs/benchmarks.md is stale: run python -m benchmarks.make_docs and commit the page")
