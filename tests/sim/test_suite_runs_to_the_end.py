"""A multi-block Monte Carlo suite never hangs (issue 16): run it twice in a fresh interpreter,
cold and then with a warm persistent compilation cache, each under a timeout.

Two XLA:CPU executions started from Python threads (the vmapped Monte Carlo solves of two
blocks) used to deadlock XLA's thread pool; run_suite now runs scenarios one after another.
"""

from __future__ import annotations

import pytest
import os
import subprocess
import sys
from pathlib import Path

from jaxcal.runtime.compile import FAST_COMPILE_FLAGS

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import sys
from jaxcal.runtime.x64 import enable_x64_and_cache
enable_x64_and_cache()
from jaxcal.sim import BlockDesign, NoiseSpec, Scenario
from jaxcal.sim.dome import Suite, run_suite
d = BlockDesign(width_m=80.0, length_m=80.0, height_m=80.0, num_tie_points=80, check_per_side=3)
noise = NoiseSpec(sigma_px=0.5, position_sigma_m=3.0)
S = lambda name, design: Scenario(name, design=design, noise=noise, trials=2, mc_method="vmap")
out = run_suite(Suite("two blocks", (S("nadir", d), S("obliques", d.replace(oblique_every=3)))))
rep = out["report"]
assert rep["solver_compiles"]["blocks"] == 2, rep["solver_compiles"]
for s in rep["scenarios"]:
    assert s["monte_carlo"]["trials"] == 2 and s["monte_carlo"]["method"] == "vmap"
    print(s["name"], s["z_rmse_m"], s["dome_amplitude_m"], s["dome_amplitude_se_m"])
"""


def _run(cache: Path, timeout: float) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAXCAL_CACHE_DIR=str(cache), MPLBACKEND="Agg",
               XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE_FLAGS}".strip())
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_a_two_block_monte_carlo_suite_finishes_cold_and_with_a_warm_cache(tmp_path):
    cache = tmp_path / "jax_cache"
    cold = _run(cache, timeout=120)  # subprocess.TimeoutExpired fails the test: a hang
    assert any(cache.iterdir()), "the cold run wrote no compilation cache entries"
    warm = _run(cache, timeout=90)
    assert cold == warm  # same noise seeds, same numbers
