"""`jaxcal calib-diff` and jaxcal.calib.diff against independent references: the closed-form
chi-square of one perturbed parameter (d^2 / (sa^2 + sb^2), p from erfc), a numpy inverse of
Ca + Cb for correlated parameters, identical files (all zero), the pinhole focal-change
displacement df * x_n at a corner, a principal-point shift absorbed by a rotation; the CLI's
contract keys and its one-line refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jaxcal.calib.diff import compare_calibrations
from jaxcal.cli import main as cli
from jaxcal.io.calibration import load_calibration

NAMES = ("fx", "fy", "cx", "cy")  # PINHOLE
W, H = 640, 480
BASE = {"fx": 500.0, "fy": 500.0, "cx": (W - 1) / 2, "cy": (H - 1) / 2}
CONTRACT_KEYS = ("params", "chi2", "dof", "p_value", "max_displacement_px", "mean_displacement_px")
PARAM_KEYS = {"name", "a", "b", "difference", "sigma", "z"}


def _write(path, params=None, sigma=None, covariance=None, model="PINHOLE", width=W, height=H, **extra):
    """A minimal calibration.json with the keys load_calibration reads."""
    d = {"model": model, "width": width, "height": height, "params": dict(params or BASE),
         "sigma": dict(sigma if sigma is not None else {n: 0.5 for n in NAMES}), **extra}
    if covariance is not None:
        d["covariance"] = np.asarray(covariance).tolist()
    path.write_text(json.dumps(d))
    return path


def _pair(tmp_path, a=None, b=None, **kw):
    pa = _write(tmp_path / "A.json", **(a or {}))
    pb = _write(tmp_path / "B.json", **(b or {}))
    return compare_calibrations(load_calibration(pa), load_calibration(pb), **kw)


def _row(diff, name):
    return next(r for r in diff.report["params"] if r["name"] == name)


def test_one_perturbed_parameter_gives_the_closed_form_chi2_z_and_p(tmp_path):
    sa, sb, d = 0.8, 0.6, 2.5
    held = {"fy": 0.0, "cx": 0.0, "cy": 0.0}
    cov_a, cov_b = np.diag([sa**2, 0, 0, 0]), np.diag([sb**2, 0, 0, 0])
    diff = _pair(tmp_path, a={"sigma": {"fx": sa, **held}, "covariance": cov_a},
                 b={"params": {**BASE, "fx": BASE["fx"] + d}, "sigma": {"fx": sb, **held},
                    "covariance": cov_b})
    r = diff.report
    assert r["dof"] == 1 and r["num_tested"] == 1
    assert r["chi2"] == pytest.approx(d**2 / (sa**2 + sb**2), rel=1e-12)
    fx = _row(diff, "fx")
    assert fx["difference"] == pytest.approx(d, rel=1e-12)
    assert fx["sigma"] == pytest.approx(math.hypot(sa, sb), rel=1e-12)
    assert fx["z"] == pytest.approx(d / math.hypot(sa, sb), rel=1e-12)
    # chi-square with 1 dof: p = P(|N(0,1)| > |z|) = erfc(|z| / sqrt 2)
    assert r["p_value"] == pytest.approx(math.erfc(abs(fx["z"]) / math.sqrt(2)), rel=1e-9)
    for n in ("fy", "cx", "cy"):  # held: excluded from the test, and said so
        assert _row(diff, n)["z"] is None and _row(diff, n)["sigma"] is None
    assert any("left out of the test" in n and "fy, cx, cy" in n for n in r["notes"])


def test_correlated_covariance_chi2_equals_the_numpy_inverse(tmp_path):
    rng = np.random.default_rng(3)
    scale = np.array([0.7, 0.6, 0.4, 0.3])
    la, lb = rng.normal(size=(4, 4)), rng.normal(size=(4, 4))
    cov_a = np.outer(scale, scale) * (la @ la.T / 4 + 0.2 * np.eye(4))
    cov_b = np.outer(scale, scale) * (lb @ lb.T / 4 + 0.2 * np.eye(4))
    d = np.array([1.2, -0.4, 0.9, 0.3])
    pb = {n: BASE[n] + x for n, x in zip(NAMES, d)}
    diff = _pair(tmp_path, a={"sigma": dict(zip(NAMES, np.sqrt(np.diag(cov_a)))), "covariance": cov_a},
                 b={"params": pb, "sigma": dict(zip(NAMES, np.sqrt(np.diag(cov_b)))), "covariance": cov_b})
    r = diff.report
    assert r["dof"] == 4
    assert r["chi2"] == pytest.approx(float(d @ np.linalg.inv(cov_a + cov_b) @ d), rel=1e-9)
    for i, n in enumerate(NAMES):  # z by hand
        assert _row(diff, n)["z"] == pytest.approx(d[i] / math.sqrt(cov_a[i, i] + cov_b[i, i]), rel=1e-12)
    assert not any("no covariance" in n for n in r["notes"])


def test_rank_deficient_covariance_reports_the_rank_used(tmp_path):
    # fx and fy perfectly correlated in both: Ca + Cb has rank 3 of 4
    cov = np.diag([0.25, 0.25, 0.25, 0.25])
    cov[0, 1] = cov[1, 0] = 0.25
    pb = {**BASE, "fx": BASE["fx"] + 1.0, "fy": BASE["fy"] + 1.0}
    diff = _pair(tmp_path, a={"covariance": cov}, b={"params": pb, "covariance": cov})
    r = diff.report
    assert r["dof"] == 3
    # along the degenerate direction (1, 1)/sqrt 2 the combined variance is 2 * 0.5 = 1
    assert r["chi2"] == pytest.approx(2.0, rel=1e-9)
    assert any("rank 3 of 4" in n for n in r["notes"])


def test_missing_covariance_uses_the_diagonal_sigma_and_says_so(tmp_path):
    pb = {**BASE, "cx": BASE["cx"] + 0.3, "cy": BASE["cy"] - 0.4}
    diff = _pair(tmp_path, b={"params": pb})
    r = diff.report
    assert r["chi2"] == pytest.approx(sum(x["z"] ** 2 for x in r["params"]), rel=1e-12)
    assert sum("no covariance: its diagonal sigma used" in n for n in r["notes"]) == 2


def test_verdict_says_differ_significantly_only_when_p_below_001(tmp_path):
    big = _pair(tmp_path, b={"params": {**BASE, "fx": BASE["fx"] + 5.0}}).report  # z = 7.1
    assert big["p_value"] < 0.01 and "differ significantly (p = " in big["verdict"]
    small = _pair(tmp_path, b={"params": {**BASE, "fx": BASE["fx"] + 1.0}}).report  # z = 1.4
    assert small["p_value"] > 0.01 and "no significant difference" in small["verdict"]


def test_all_parameters_held_gives_no_test_and_says_so(tmp_path):
    held = {n: 0.0 for n in NAMES}
    r = _pair(tmp_path, a={"sigma": held}, b={"params": {**BASE, "fx": 501.0}}).report
    assert r["chi2"] is None and r["p_value"] is None and r["dof"] == 0
    assert r["verdict"].startswith("No chi-square test")


def test_identical_files_give_zero_chi2_and_zero_displacement(tmp_path):
    diff = _pair(tmp_path)
    r = diff.report
    assert r["chi2"] == 0.0 and r["dof"] == 4 and r["p_value"] == pytest.approx(1.0)
    assert all(x["difference"] == 0.0 and x["z"] == 0.0 for x in r["params"])
    assert r["max_displacement_px"] < 1e-9 and r["mean_displacement_px"] < 1e-9
    assert r["rotation_removed"]["max_displacement_px"] < 1e-9
    assert r["num_grid_pixels_valid"] == 33 * 25


def test_pure_focal_change_displacement_at_a_corner_is_df_times_xn(tmp_path):
    df = 2.0
    pb = {**BASE, "fx": BASE["fx"] + df, "fy": BASE["fy"] + df}
    diff = _pair(tmp_path, b={"params": pb})
    # pinhole, same ray: u_B - u_A = df * x_n with x_n = (u - cx) / f
    for iy, ix in ((0, 0), (0, -1), (-1, 0), (-1, -1)):
        u, v = diff.pixels[iy, ix]
        assert (u, v) == (0.0 if ix == 0 else W - 1.0, 0.0 if iy == 0 else H - 1.0)
        want = df * np.array([(u - BASE["cx"]) / BASE["fx"], (v - BASE["cy"]) / BASE["fy"]])
        np.testing.assert_allclose(diff.displacement[iy, ix], want, rtol=0, atol=1e-9)
    corner = df * math.hypot(BASE["cx"] / BASE["fx"], BASE["cy"] / BASE["fy"])
    assert diff.report["max_displacement_px"] == pytest.approx(corner, rel=1e-9)
    np.testing.assert_allclose(diff.displacement[12, 16], 0.0, atol=1e-9)  # grid centre = (cx, cy)


def test_principal_point_shift_is_mostly_absorbed_by_a_rotation(tmp_path):
    f = 1500.0
    a = {**BASE, "fx": f, "fy": f}
    diff = _pair(tmp_path, a={"params": a}, b={"params": {**a, "cx": a["cx"] + 1.0}})
    r = diff.report
    # pinhole: a cx shift moves every pixel by exactly (1, 0)
    np.testing.assert_allclose(diff.displacement, np.broadcast_to([1.0, 0.0], diff.displacement.shape),
                               atol=1e-9)
    assert r["max_displacement_px"] == pytest.approx(1.0, abs=1e-9)
    rot = r["rotation_removed"]
    assert rot["max_displacement_px"] < 0.1 and rot["mean_displacement_px"] < 0.05
    assert np.radians(rot["angle_deg"]) == pytest.approx(math.atan(1.0 / f), rel=0.1)


def test_pixel_origins_are_honoured(tmp_path):
    colmap = {**BASE, "cx": BASE["cx"] + 0.5, "cy": BASE["cy"] + 0.5}  # the same camera
    diff = _pair(tmp_path, b={"params": colmap, "pixel_origin": "colmap"})
    r = diff.report
    assert all(abs(x["difference"]) < 1e-12 for x in r["params"])
    assert r["max_displacement_px"] < 1e-9
    assert any("pixel origins differ" in n for n in r["notes"])


# ----------------------------------------------------------------------------- CLI


def test_cli_writes_diff_json_with_the_contract_keys(tmp_path, capsys):
    a = _write(tmp_path / "A.json")
    b = _write(tmp_path / "B.json", params={**BASE, "fx": BASE["fx"] + 5.0})
    out = tmp_path / "out"
    assert cli(["calib-diff", str(a), str(b), "--out", str(out)]) == 0
    report = json.loads((out / "diff.json").read_text())
    for k in CONTRACT_KEYS:
        assert k in report
    assert [p["name"] for p in report["params"]] == list(NAMES)
    assert all(set(p) == PARAM_KEYS for p in report["params"])
    assert _row_json(report, "fx")["z"] == pytest.approx(5.0 / math.hypot(0.5, 0.5), rel=1e-12)
    md = (out / "diff.md").read_text()
    assert "differ significantly (p = " in md and "|z\\| > 3" in md
    assert (out / "displacement.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "differ significantly" in capsys.readouterr().out
    # no silent overwrite; --overwrite replaces
    assert cli(["calib-diff", str(a), str(b), "--out", str(out)]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert cli(["calib-diff", str(a), str(b), "--out", str(out), "--overwrite"]) == 0


def _row_json(report, name):
    return next(r for r in report["params"] if r["name"] == name)


@pytest.mark.parametrize("case", ["resolution", "model", "missing", "malformed"])
def test_cli_refuses_bad_input_with_one_line_and_exit_2(tmp_path, capsys, case):
    a = _write(tmp_path / "A.json")
    b = tmp_path / "B.json"
    if case == "resolution":
        _write(b, width=2 * W, height=2 * H)
        want = [f"A.json is PINHOLE {W}x{H}", f"B.json is PINHOLE {2 * W}x{2 * H}", "--scale-to"]
    elif case == "model":
        _write(b, model="SIMPLE_PINHOLE", params={"f": 500.0, "cx": BASE["cx"], "cy": BASE["cy"]},
               sigma={"f": 0.5, "cx": 0.5, "cy": 0.5})
        want = [f"A.json is PINHOLE {W}x{H}", f"B.json is SIMPLE_PINHOLE {W}x{H}", "same model"]
    elif case == "missing":
        want = ["B.json does not exist"]
    else:
        b.write_text('{"model": "PINHOLE",\n "params": }')
        want = ["B.json:2: not valid JSON"]
    out = tmp_path / "out"
    assert cli(["calib-diff", str(a), str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in want), err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()
