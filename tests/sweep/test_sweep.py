"""`jaxcal sweep`: a tiny grid end to end (serial, Dask LocalCluster), resume, refusals, bad input.

References: the serial run (same tasks, same seeds, this process) for the Dask results; the
grid arithmetic (cells x trials) for the table; the simulator's own `run_trials` for trial
metrics. The Dask runs are slow (cluster start-up plus one JAX compile per worker process).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jaxcal.cli import main

TINY = """
title = "tiny sweep"

[sweep]
trials = 2
batch = {batch}

[sweep.axes]
"noise.sigma_px" = [0.3, 0.6]
"noise.position_sigma_m" = ["gnss", "rtk"]

[defaults]
mc_method = "loop"
seed = {seed}

[defaults.block]
width_m = 80.0
length_m = 80.0
height_m = 60.0
num_tie_points = 120
gcp_layout = "corners"
check_per_side = 3

[defaults.block.terrain]
kind = "flat"

[defaults.block.camera]
model = "OPENCV"
k1 = -0.02
k2 = 0.01
k3 = 0.0

[[scenario]]
name = "selfcal"
calibration = "self"
"""

CELLS, TRIALS = 4, 2
AXES = ("noise.sigma_px", "noise.position_sigma_m")


def _config(tmp_path, name="sweep.toml", seed=0, batch=1, text=None):
    p = tmp_path / name
    p.write_text(text if text is not None else TINY.format(seed=seed, batch=batch))
    return p


def _rows(folder):
    from jaxcal.sweep import read_results

    return read_results(folder / "results.csv")


def _state(folder):
    return json.loads((folder / "sweep.json").read_text())


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    cfg = _config(tmp)
    out = tmp / "serial"
    assert main(["sweep", str(cfg), "--out", str(out), "--serial"]) == 0
    return cfg, out


def test_serial_sweep_writes_one_row_per_cell_and_trial(serial_run):
    cfg, out = serial_run
    rows = _rows(out)
    st = _state(out)
    assert len(rows) == CELLS * TRIALS == st["rows"]
    assert st["tasks_total"] == st["tasks_done"] == CELLS * TRIALS  # batch = 1 trial per task
    assert st["tasks_failed"] == 0 and st["resumed_tasks"] == 0
    for axis in AXES:
        assert axis in rows[0]
    # every combination once per trial
    combos = {(r["noise.sigma_px"], r["noise.position_sigma_m"], r["trial"]) for r in rows}
    assert combos == {(s, p, k) for s in (0.3, 0.6) for p in ("gnss", "rtk") for k in range(TRIALS)}
    for r in rows:
        assert r["converged"] is True and r["termination"] == "converged"
        assert all(math.isfinite(r[k]) for k in ("z_rmse_m", "xy_rmse_m", "dome_amplitude_m"))
    assert (out / "report.md").is_file()
    for f in ("axis_noise_sigma_px.png", "axis_noise_position_sigma_m.png"):
        assert (out / f).stat().st_size > 1000


@pytest.mark.slow
def test_sweep_rows_equal_the_simulators_monte_carlo(serial_run):
    """Cell (0.6 px, rtk), both trials: the same numbers as jaxcal.sim.montecarlo.run_trials
    (which solves with the covariance on, another compiled program: equal to the solver's
    rounding, 1e-9 m; slow for that second compile)."""
    from jaxcal.sim.dome import get_block, scenario_inputs
    from jaxcal.sim.montecarlo import run_trials
    from jaxcal.sweep import load_sweep

    cfg, out = serial_run
    sc = load_sweep(cfg)
    ci = next(c.index for c in sc.cells if c.as_dict() == {"noise.sigma_px": 0.6, "noise.position_sigma_m": "rtk"})
    scen = sc.scenarios[ci][0]
    block = get_block(scen.design)
    intr0, prior, names = scenario_inputs(scen, block, None)
    ref = run_trials(block, scen, intr0, prior, names, TRIALS, method="loop")["trials"]
    rows = sorted((r for r in _rows(out) if r["cell"] == ci), key=lambda r: r["trial"])
    for r, m in zip(rows, ref, strict=True):
        for k in ("z_rmse_m", "xy_rmse_m", "dome_amplitude_m"):
            assert r[k] == pytest.approx(m[k], rel=1e-9, abs=1e-9)


def test_rerun_resumes_and_does_no_new_work(serial_run, capsys):
    cfg, out = serial_run
    before = _state(out)
    parts = {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()}
    assert main(["sweep", str(cfg), "--out", str(out), "--serial"]) == 0
    st = _state(out)
    assert st["tasks_done"] == before["tasks_done"] == st["tasks_total"]
    assert st["resumed_tasks"] == st["tasks_total"]
    assert st["rows"] == before["rows"]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()} == parts


def test_a_killed_run_resumes_only_the_missing_tasks(serial_run, tmp_path):
    """A run killed after some tasks leaves their parts; the rerun runs only the others."""
    import shutil

    cfg, out = serial_run
    part = tmp_path / "part"
    shutil.copytree(out, part)
    ids = sorted(p.stem for p in (part / "parts").iterdir())
    for tid in ids[:3]:
        (part / "parts" / f"{tid}.csv").unlink()
    assert main(["sweep", str(cfg), "--out", str(part), "--serial"]) == 0
    st = _state(part)
    assert st["resumed_tasks"] == len(ids) - 3 and st["tasks_done"] == len(ids)
    a = sorted(_rows(part), key=lambda r: (r["cell"], r["trial"]))
    b = sorted(_rows(out), key=lambda r: (r["cell"], r["trial"]))
    assert [r["z_rmse_m"] for r in a] == pytest.approx([r["z_rmse_m"] for r in b], rel=1e-9)


def test_a_different_sweep_in_the_same_folder_is_refused(serial_run, tmp_path, capsys):
    _, out = serial_run
    other = _config(tmp_path, "other.toml", seed=5)
    before = _state(out)
    assert main(["sweep", str(other), "--out", str(out), "--serial"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "different sweep" in err and "--overwrite" in err
    assert _state(out) == before


def test_overwrite_replaces_never_merges(serial_run, tmp_path):
    import shutil

    _, out = serial_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "stray.txt").write_text("old\n")
    text = TINY.format(seed=0, batch=1).replace('"noise.position_sigma_m" = ["gnss", "rtk"]',
                                                 '"noise.position_sigma_m" = ["rtk"]')
    cfg = _config(tmp_path, "one.toml", text=text.replace("sigma_px\" = [0.3, 0.6]", "sigma_px\" = [0.6]"))
    assert main(["sweep", str(cfg), "--out", str(copy), "--serial", "--overwrite"]) == 0
    assert not (copy / "stray.txt").exists()
    rows = _rows(copy)
    assert len(rows) == TRIALS and _state(copy)["resumed_tasks"] == 0


def _bad(tmp_path, capsys, text, *extra):
    cfg = _config(tmp_path, "bad.toml", text=text)
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--serial", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
    return err


def test_an_unknown_axis_key_lists_the_valid_keys(tmp_path, capsys):
    text = TINY.format(seed=0, batch=1).replace('"noise.sigma_px"', '"noise.sigma_pix"')
    err = _bad(tmp_path, capsys, text)
    assert "bad.toml" in err and "'noise.sigma_pix'" in err and "noise.sigma_px" in err
    assert "block.height_m" in err


def test_an_empty_sweep_is_refused(tmp_path, capsys):
    text = TINY.format(seed=0, batch=1)
    head, _, tail = text.partition("[sweep.axes]")
    no_axes = head + tail.split("\n", 3)[3]
    assert "empty" in _bad(tmp_path, capsys, no_axes)
    assert "empty list" in _bad(tmp_path, capsys, text.replace("[0.3, 0.6]", "[]"))


def test_a_bad_axis_value_names_the_file_and_key(tmp_path, capsys):
    err = _bad(tmp_path, capsys, TINY.format(seed=0, batch=1).replace("[0.3, 0.6]", "[0.3, -1.0]"))
    assert "bad.toml" in err and "noise.sigma_px" in err and "-1.0" in err


@pytest.mark.parametrize("kind", ["a_file", "under_a_file", "not_a_sweep"])
def test_an_unusable_out_is_refused_and_left_as_it_was(tmp_path, capsys, kind):
    cfg = _config(tmp_path)
    if kind == "a_file":
        out = tmp_path / "out.txt"
        out.write_text("x\n")
    elif kind == "under_a_file":
        (tmp_path / "f").write_text("x\n")
        out = tmp_path / "f" / "out"
    else:
        out = tmp_path / "out"
        out.mkdir()
        (out / "notes.txt").write_text("mine\n")
    listing = sorted(p.name for p in tmp_path.iterdir())
    assert main(["sweep", str(cfg), "--out", str(out), "--serial"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("jaxcal sweep: error: --out"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing
    if kind == "not_a_sweep":
        assert "not a sweep" in err and sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_a_camera_its_model_cannot_hold_is_refused_before_any_task_runs(tmp_path, capsys):
    err = _bad(tmp_path, capsys, TINY.format(seed=0, batch=1).replace("k3 = 0.0", "k3 = 0.001"))
    assert "bad.toml" in err and "k3" in err and "FULL_OPENCV" in err


def test_a_scheduler_that_does_not_answer_is_one_line_within_the_timeout(tmp_path, capsys):
    import socket
    import time

    pytest.importorskip("distributed")

    with socket.socket() as sock:  # a free port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cfg = _config(tmp_path)
    t0 = time.perf_counter()
    rc = main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{port}",
               "--connect-timeout", "2"])
    took = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert f"127.0.0.1:{port}" in err and "2 s" in err
    assert took < 15
    assert not (tmp_path / "o").exists()


def _dask(cfg, out, *extra):
    pytest.importorskip("distributed")
    return main(["sweep", str(cfg), "--out", str(out), "--workers", "2", *extra])


@pytest.mark.slow
def test_dask_sweep_equals_the_serial_run(serial_run, tmp_path):
    cfg, out = serial_run
    dout = tmp_path / "dask"
    assert _dask(cfg, dout) == 0
    st = _state(dout)
    assert st["tasks_done"] == st["tasks_total"] and st["tasks_failed"] == 0
    key = lambda r: (r["cell"], r["trial"])  # noqa: E731
    a, b = sorted(_rows(dout), key=key), sorted(_rows(out), key=key)
    assert len(a) == len(b) == CELLS * TRIALS
    for ra, rb in zip(a, b, strict=True):
        assert [ra[k] for k in AXES] == [rb[k] for k in AXES]
        for k in ("z_rmse_m", "xy_rmse_m", "dome_amplitude_m", "z_mean_m"):
            assert ra[k] == pytest.approx(rb[k], rel=1e-9, abs=1e-12)
    # the rerun resumes every task, through Dask too
    assert _dask(cfg, dout) == 0
    st2 = _state(dout)
    assert st2["tasks_done"] == st["tasks_done"] and st2["resumed_tasks"] == st2["tasks_total"]


@pytest.mark.slow
def test_a_killed_workers_task_is_retried_and_nothing_is_lost(serial_run, tmp_path, monkeypatch):
    from jaxcal.sweep.run import KILL_ONCE_ENV

    cfg, out = serial_run
    marker = tmp_path / "killed.txt"
    monkeypatch.setenv(KILL_ONCE_ENV, str(marker))
    dout = tmp_path / "dask"
    assert _dask(cfg, dout) == 0
    assert marker.is_file()  # a worker did die
    st = _state(dout)
    assert st["tasks_done"] == st["tasks_total"] and st["tasks_failed"] == 0
    rows = _rows(dout)
    assert len(rows) == CELLS * TRIALS
    assert len({(r["cell"], r["trial"]) for r in rows}) == len(rows)  # no duplicates
    ref = {(r["cell"], r["trial"]): r["z_rmse_m"] for r in _rows(out)}
    assert all(r["z_rmse_m"] == pytest.approx(ref[(r["cell"], r["trial"])], rel=1e-9) for r in rows)
    np.testing.assert_equal(sorted(ref), sorted((r["cell"], r["trial"]) for r in rows))


def test_the_example_sweep_file_loads_as_its_comment_says():
    from pathlib import Path

    from jaxcal.sweep import load_sweep
    from jaxcal.sweep.run import make_tasks

    path = Path(__file__).resolve().parents[2] / "examples" / "sweep" / "sweep.toml"
    cfg = load_sweep(path)
    assert cfg.axis_names == ("block.height_m", "noise.sigma_px")
    assert len(cfg.cells) == 4 and cfg.scenario_names == ("nadir_selfcal", "selfcal_rtk")
    tasks = make_tasks(cfg)
    assert len(tasks) == 16 and all(t.trial_stop - t.trial_start == 2 for t in tasks)
    # every cell's values reached the scenarios
    heights = {(t.cell, t.scenario.design.height_m, t.scenario.noise.sigma_px) for t in tasks}
    assert heights == {(c.index, c.as_dict()["block.height_m"], c.as_dict()["noise.sigma_px"]) for c in cfg.cells}
    assert {t.scenario.noise.position_sigma_m for t in tasks if t.scenario.name == "selfcal_rtk"} == {0.025}


@pytest.mark.slow
def test_a_sweep_killed_mid_run_resumes_without_loss_or_duplicates(serial_run, tmp_path):
    """SIGKILL the `jaxcal sweep --serial` process once its first task is written; the rerun
    resumes the finished tasks and ends with the serial run's rows, each once."""
    import os
    import signal
    import subprocess
    import sys
    import time

    cfg, ref_out = serial_run
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "jaxcal", "sweep", str(cfg), "--out", str(out), "--serial"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "parts").is_dir() and any((out / "parts").glob("*.csv")):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = len(list((out / "parts").glob("*.csv")))
    assert 1 <= done < CELLS * TRIALS
    assert main(["sweep", str(cfg), "--out", str(out), "--serial"]) == 0
    st = _state(out)
    assert st["resumed_tasks"] == done and st["tasks_done"] == st["tasks_total"]
    rows = _rows(out)
    assert len(rows) == CELLS * TRIALS == len({(r["cell"], r["trial"]) for r in rows})
    ref = {(r["cell"], r["trial"]): r["z_rmse_m"] for r in _rows(ref_out)}
    assert all(r["z_rmse_m"] == pytest.approx(ref[(r["cell"], r["trial"])], rel=1e-9) for r in rows)


def test_trials_that_did_not_converge_enter_no_mean(serial_run, tmp_path):
    from jaxcal.sweep import load_sweep
    from jaxcal.sweep.summary import axis_stats, write_summary

    cfg, out = serial_run
    rows = _rows(out)
    cell0 = [r for r in rows if r["cell"] == 0]
    for r in cell0:
        r["converged"] = False
    write_summary(tmp_path, load_sweep(cfg), rows, _state(out))
    line = next(ln for ln in (tmp_path / "report.md").read_text().splitlines() if ln.endswith(f"0/{TRIALS} |"))
    assert "| - | - |" in line
    v0 = cell0[0]["noise.sigma_px"]
    kept = [r["z_rmse_m"] for r in rows if r["noise.sigma_px"] == v0 and r["converged"]]
    (value, mean, _, n), = [p for p in axis_stats(rows, "noise.sigma_px", "z_rmse_m")["selfcal"] if p[0] == v0]
    assert n == len(kept) == CELLS // 2 * TRIALS - TRIALS and mean == pytest.approx(np.mean(kept), rel=1e-12)


@pytest.mark.slow
def test_batched_tasks_give_the_loops_rows(serial_run, tmp_path):
    """mc_method = "batched" with 2 trials per task (one shared linearisation per task): every
    row converged, and the metrics equal the loop's to the loop's own tolerance (the LM stops
    ~1e-4 relative from the minimum in intrinsics; the batched solve ~1e-10)."""
    cfg, out = serial_run
    text = TINY.format(batch=2, seed=0).replace('mc_method = "loop"', 'mc_method = "batched"')
    p = _config(tmp_path, text=text)
    assert main(["sweep", str(p), "--out", str(tmp_path / "b"), "--serial"]) == 0
    ref = {(r["cell"], r["trial"]): r for r in _rows(out)}
    rows = _rows(tmp_path / "b")
    assert len(rows) == len(ref) == CELLS * TRIALS
    for r in rows:
        m = ref[(r["cell"], r["trial"])]
        assert r["converged"] and r["termination"] == "converged"
        for k in ("z_rmse_m", "xy_rmse_m"):
            assert r[k] == pytest.approx(m[k], rel=1e-3, abs=1e-6)
