"""`jaxcal adjust` end to end on a small BAL block: report.json keys and values checked against
an independent numpy Snavely cost of the input and of adjusted.txt; no silent overwrite;
one-line errors for bad input; --calibration handling."""

from __future__ import annotations

import bz2
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jaxcal.cli import main as cli

DATA = Path(__file__).resolve().parent / "data"
BLOCK = DATA / "bal" / "synthetic-10.txt"
CONTRACT_KEYS = ("initial_cost", "final_cost", "rms_px", "iterations", "termination", "compile_time_s",
                 "solve_time_s", "num_cameras", "num_points", "num_observations")


def _numpy_bal_cost(path):
    """0.5 sum r^2 of a BAL file, parsed and projected with numpy only (Rodrigues, Snavely)."""
    opener = bz2.open if str(path).endswith(".bz2") else open
    with opener(path, "rt") as f:
        tok = f.read().split()
    n_cam, n_pt, n_obs = (int(t) for t in tok[:3])
    obs = np.array(tok[3 : 3 + 4 * n_obs], dtype=float).reshape(n_obs, 4)
    v = np.array(tok[3 + 4 * n_obs :], dtype=float)
    cams, pts = v[: 9 * n_cam].reshape(n_cam, 9), v[9 * n_cam :].reshape(n_pt, 3)
    c, X = cams[obs[:, 0].astype(int)], pts[obs[:, 1].astype(int)]
    th = np.linalg.norm(c[:, :3], axis=1, keepdims=True)
    k = c[:, :3] / th
    P = X * np.cos(th) + np.cross(k, X) * np.sin(th) + k * np.sum(k * X, 1, keepdims=True) * (1 - np.cos(th))
    P = P + c[:, 3:6]
    p = -P[:, :2] / P[:, 2:3]
    r2 = np.sum(p * p, 1)
    uv = (c[:, 6] * (1 + c[:, 7] * r2 + c[:, 8] * r2**2))[:, None] * p
    return 0.5 * np.sum((uv - obs[:, 2:]) ** 2), (n_cam, n_pt, n_obs)


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    out = tmp_path_factory.mktemp("adjust") / "run"
    rc = cli(["adjust", str(BLOCK), "--out", str(out), "--max-iterations", "50", "--quiet"])
    return rc, out


def test_adjust_writes_report_with_the_contract_keys(adjusted):
    rc, out = adjusted
    assert rc == 0
    report = json.loads((out / "report.json").read_text())
    for key in CONTRACT_KEYS:
        assert key in report, key
    assert (report["num_cameras"], report["num_points"], report["num_observations"]) == (10, 200, 700)
    assert report["termination"] in ("converged", "max_steps")
    assert 1 <= report["iterations"] <= 50
    assert report["compile_time_s"] >= 0 and report["solve_time_s"] > 0
    assert "solver" in report and (out / "summary.txt").read_text().startswith("jaxcal adjust summary")
    # the predicted cost of every path the plan could take, the one it took among them
    est = report["solver"]["linear_solver_estimates"]
    chosen = report["settings"]["linear_solver"]
    assert chosen in est and all(v > 0 for v in est.values())
    assert est[chosen] == min(est.values())  # requested "auto": the cheapest
    assert chosen in (out / "summary.txt").read_text()


def test_adjust_costs_agree_with_an_independent_numpy_cost(adjusted):
    _, out = adjusted
    report = json.loads((out / "report.json").read_text())
    initial, _ = _numpy_bal_cost(BLOCK)
    final, sizes = _numpy_bal_cost(out / "adjusted.txt")
    assert sizes == (10, 200, 700)
    np.testing.assert_allclose(report["initial_cost"], initial, rtol=1e-9)
    np.testing.assert_allclose(report["final_cost"], final, rtol=1e-9)
    assert final < 0.2 * initial  # noise 0.5 px: ~0.125 px^2 per observation at the optimum
    # RMS per observation (2-D point, OpenCV's convention): sqrt(sum |r|^2 / n_obs)
    np.testing.assert_allclose(report["rms_px"], np.sqrt(2 * final / 700), rtol=1e-6)


def test_adjusted_txt_is_readable_by_read_bal(adjusted):
    from jaxcal.io import read_bal

    _, out = adjusted
    p = read_bal(out / "adjusted.txt")
    assert (p.num_images, p.num_points, p.num_observations) == (10, 200, 700)


def test_adjust_refuses_to_overwrite_without_flag(adjusted, capsys):
    _, out = adjusted
    before = (out / "report.json").read_bytes()
    rc = cli(["adjust", str(BLOCK), "--out", str(out), "--quiet"])
    assert rc == 2
    assert "exists and is not empty; pass --overwrite" in capsys.readouterr().err
    assert (out / "report.json").read_bytes() == before


def test_adjust_with_overwrite_replaces_the_outputs(adjusted, tmp_path):
    _, out = adjusted
    again = tmp_path / "again"
    shutil.copytree(out, again)
    (again / "report.json").write_text("{}")
    rc = cli(["adjust", str(BLOCK), "--out", str(again), "--max-iterations", "50", "--quiet", "--overwrite"])
    assert rc == 0
    assert json.loads((again / "report.json").read_text())["final_cost"] == json.loads(
        (out / "report.json").read_text())["final_cost"]


def _bad_bal(tmp_path):
    lines = BLOCK.read_text().splitlines()
    lines[3] = "0 1 2.5"
    path = tmp_path / "broken.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("case", ["missing", "suffix", "malformed", "calibration_for_bal", "mode_without_calibration",
                                  "bad_calibration_json"])
def test_bad_input_gives_a_one_line_error(tmp_path, capsys, case):
    out = tmp_path / "out"
    args = ["adjust", str(BLOCK), "--out", str(out), "--quiet"]
    if case == "missing":
        args[1], want = str(tmp_path / "nope.txt"), "nope.txt does not exist"
    elif case == "suffix":
        (tmp_path / "p.csv").write_text("1,2\n")
        args[1], want = str(tmp_path / "p.csv"), "unknown input type"
    elif case == "malformed":
        args[1], want = str(_bad_bal(tmp_path)), "broken.txt:4: observation 2 of 700"
    elif case == "calibration_for_bal":
        calib = tmp_path / "calibration.json"
        calib.write_text(json.dumps({"model": "OPENCV", "width": 640, "height": 480,
                                     "params": dict(fx=500, fy=500, cx=320, cy=240, k1=0, k2=0, p1=0, p2=0),
                                     "sigma": dict(fx=1, fy=1, cx=1, cy=1, k1=0.01, k2=0.01, p1=1e-3, p2=1e-3)}))
        args += ["--calibration", str(calib), "--calibration-mode", "prior"]
        want = "camera model 'OPENCV' differs from the problem's model 'BAL'"
    elif case == "mode_without_calibration":
        args += ["--calibration-mode", "fixed"]
        want = "--calibration and --calibration-mode fixed|prior go together"
    else:
        calib = tmp_path / "calibration.json"
        calib.write_text('{"model": "OPENCV",\n "params": }')
        args += ["--calibration", str(calib), "--calibration-mode", "fixed"]
        want = "calibration.json:2: not valid JSON"
    rc = cli(args)
    err = capsys.readouterr().err
    assert rc == 2
    assert want in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def _cup_calibration(tmp_path, problem, sigma_scale=1.0):
    from jaxcal.camera import get_model, shift_pixel_origin

    model = get_model(problem.model)
    opencv_params = shift_pixel_origin(problem.model, problem.intrinsics[0], -0.5)  # calibration.json: OpenCV origin
    calib = {"model": problem.model, "width": int(problem.camera_sizes[0, 0]), "height": int(problem.camera_sizes[0, 1]),
             "params": dict(zip(model.param_names, map(float, opencv_params))),
             "sigma": {n: sigma_scale * (i + 1) for i, n in enumerate(model.param_names)}}
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(calib))
    return path


def test_calibration_fixed_and_prior_set_intrinsics_and_prior_of_every_group(tmp_path):
    from jaxcal.io.calibration import apply_calibration, load_calibration
    from jaxcal.io.colmap import read_colmap

    problem = read_colmap(DATA / "colmap" / "cup")
    calib = load_calibration(_cup_calibration(tmp_path, problem))
    fixed, free = apply_calibration(problem, calib, "fixed")
    assert free == ()
    np.testing.assert_allclose(fixed.intrinsics, np.tile(problem.intrinsics[0], (problem.num_cameras, 1)), atol=1e-12)
    prior, free = apply_calibration(problem, calib, "prior")
    p = len(free)
    assert free == tuple(calib["params"])  # every sigma > 0 -> every parameter free under the prior
    np.testing.assert_allclose(prior.intrinsic_prior_mean[0], problem.intrinsics[0], atol=1e-12)
    np.testing.assert_allclose(np.diag(prior.intrinsic_prior_cov[0]), np.arange(1, p + 1) ** 2.0)
    with pytest.raises(Exception, match="calibrated for 1x1 px"):
        bad = dict(calib, width=1, height=1)
        apply_calibration(problem, bad, "fixed")


def test_adjust_colmap_model_with_fixed_calibration_keeps_it_exactly(tmp_path):
    from jaxcal.camera import shift_pixel_origin
    from jaxcal.io.colmap import read_colmap

    problem = read_colmap(DATA / "colmap" / "cup")
    calib_path = _cup_calibration(tmp_path, problem)
    calib = json.loads(calib_path.read_text())
    out = tmp_path / "out"
    rc = cli(["adjust", str(DATA / "colmap" / "cup"), "--out", str(out), "--calibration", str(calib_path),
              "--calibration-mode", "fixed", "--max-iterations", "5", "--no-covariance", "--quiet"])
    assert rc == 0
    report = json.loads((out / "report.json").read_text())
    assert report["settings"]["calibration"]["mode"] == "fixed" and report["settings"]["refine_intrinsics"] == []
    adjusted = read_colmap(out / "adjusted")
    want = shift_pixel_origin(problem.model, np.array(list(calib["params"].values())), 0.5)  # OpenCV -> COLMAP
    np.testing.assert_array_equal(adjusted.intrinsics, np.tile(want, (problem.num_cameras, 1)))
    assert report["final_cost"] < report["initial_cost"]


@pytest.mark.parametrize("name, path", [("sparse", "sparse_cholesky"), ("banded", "banded_cholesky")])
def test_every_factorisation_is_on_the_command_line_and_reaches_the_same_cost(
        name, path, adjusted, tmp_path):
    out = tmp_path / name
    assert cli(["adjust", str(BLOCK), "--out", str(out), "--max-iterations", "50", "--quiet",
                "--linear-solver", name]) == 0
    rep = json.loads((out / "report.json").read_text())["solver"]
    ref = json.loads((adjusted[1] / "report.json").read_text())["solver"]
    assert rep["linear_solver"] == path
    assert rep["final_cost"] == pytest.approx(ref["final_cost"], rel=1e-8)


def test_point_covariance_writes_every_points_sigmas_beside_the_report(tmp_path, capsys):
    out = tmp_path / "pc"
    assert cli(["adjust", str(BLOCK), "--out", str(out), "--max-iterations", "50", "--quiet",
                "--point-covariance"]) == 0
    sig = np.load(out / "point_sigmas.npy")
    _, (_, n_pt, _) = _numpy_bal_cost(BLOCK)
    assert sig.shape == (n_pt, 3) and np.isfinite(sig).mean() > 0.9 and np.nanmin(sig) > 0
    rep = json.loads((out / "report.json").read_text())["solver"]
    assert len(rep["per_image"]["sigma_position_m"]) == rep["num_images"]
    capsys.readouterr()
    assert cli(["adjust", str(BLOCK), "--out", str(tmp_path / "no"), "--point-covariance",
                "--no-covariance", "--quiet"]) == 2
    assert "posterior covariance" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()
