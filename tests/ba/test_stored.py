"""Stored phase sets (jaxcal.runtime.stored): with JAX's persistent compilation cache on, a second process
loads the host-stepped solve's executables from disk instead of tracing, lowering and
compiling them, and takes bitwise the same steps as the process that compiled them. A set
with a host callback (the sparse Cholesky's host factorisation) is not stored. Each process
is a fresh interpreter: a loaded executable must run in a process that has lowered nothing
(LAPACK's function table is filled by lowering, see `jaxcal.runtime.stored._lapack_ready`)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r'''
import json, sys
from pathlib import Path
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
import numpy as np
import jaxcal.ba as ba
import jaxcal.ba.execution.stepped as stepped
from tests.ba.synth import make_block

traced = []
fresh = stepped._phase_jits
stepped._phase_jits = lambda: (traced.append(1), fresh())[1]
_, start = make_block(seed=3, n_img=6, n_pt=60)
out = {}
for solver in sys.argv[2].split(","):
    r = ba.solve(start, refine=ba.Refine(intrinsics="all"), gauge=ba.Gauge.first_pose_and_scale(),
                 options=ba.SolveOptions(covariance=False, linear_solver=solver))
    out[solver] = {"traced": len(traced), "cost": r.summary.final_cost,
                   "iterations": r.summary.iterations, "compile_s": r.summary.compile_time_s,
                   "points": np.asarray(r.problem.points).tolist(),
                   "files": len(list((Path(sys.argv[1]) / "jaxcal-stepped").glob("*.pkl")))}
    traced.clear()
print("RESULT " + json.dumps(out))
'''


def _run(cache, solvers):
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(cache), solvers], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and line, proc.stderr[-3000:]
    return json.loads(line[-1][7:])


def test_second_process_loads_the_phase_set_and_takes_the_same_steps(tmp_path):
    first = _run(tmp_path, "dense_cholesky,sparse_cholesky")
    dense, sparse = first["dense_cholesky"], first["sparse_cholesky"]
    assert dense["traced"] == 1 and dense["files"] == 1  # compiled, then written
    assert sparse["traced"] == 1 and sparse["files"] == 1  # a host callback: not written
    second = _run(tmp_path, "dense_cholesky")["dense_cholesky"]
    assert second["traced"] == 0  # loaded: nothing traced, lowered or compiled
    assert second["cost"] == dense["cost"] and second["iterations"] == dense["iterations"]
    assert second["points"] == dense["points"]  # bitwise


@pytest.mark.slow  # CI time (20 s); the load path is tested above
def test_damaged_file_is_compiled_again(tmp_path):
    first = _run(tmp_path, "dense_cholesky")["dense_cholesky"]
    (path,) = (tmp_path / "jaxcal-stepped").glob("*.pkl")
    path.write_bytes(path.read_bytes()[:1000])  # a truncated file
    again = _run(tmp_path, "dense_cholesky")["dense_cholesky"]
    assert again["traced"] == 1 and again["points"] == first["points"]
