"""The research-script tutorial runs as written and its numbers mean what the page says.

The page's ```python blocks are executed in order in one namespace, as a reader pasting them
into one script would; the assertions then read the variables the page defines.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

PAGE = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "research-script.md"


def python_blocks(text: str) -> list[str]:
    """The bodies of the page's ```python fences, in order."""
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.M | re.S)


def test_research_tutorial_recovers_the_camera_and_its_sigmas_match_the_monte_carlo():
    blocks = python_blocks(PAGE.read_text())
    assert len(blocks) >= 4, "the tutorial lost its code blocks"
    ns: dict = {"__name__": "tutorial"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{PAGE.name}[block {i}]", "exec"), ns)

    assert ns["result"].summary.termination == "converged"
    # self-calibration recovers the simulated camera within a few posterior sigmas
    z = (ns["estimate"] - ns["truth_free"]) / ns["sigma"]
    assert np.all(np.abs(z) < 4.0), dict(zip(ns["names"], z))
    # the focal length moved off its 1 % error towards the truth
    f = ns["names"].index("f")
    assert abs(ns["estimate"][f] - ns["truth_free"][f]) < 0.1 * abs(ns["start"][0] - ns["truth_free"][f])
    # the Monte Carlo spread matches the predicted sigma within a loose factor (20 trials: the
    # ratio scatters by about 16 %)
    assert ns["trials"].shape[0] == 20
    assert np.all((ns["ratio"] > 0.5) & (ns["ratio"] < 2.0)), dict(zip(ns["names"], ns["ratio"]))
