"""`jaxcal demo --quick` writes the contract report (slow: runs the whole comparison)."""

import json

import numpy as np
import pytest


@pytest.mark.slow
def test_demo_quick_writes_the_contract_report_plots_and_exports(tmp_path):
    from jaxcal.cli import main

    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    keys = {"name", "z_rmse_m", "xy_rmse_m", "dome_amplitude_m", "dome_percent_of_height", "corr_f_k1"}
    assert len(rep["scenarios"]) >= 6 and all(keys <= set(s) for s in rep["scenarios"])
    names = [s["name"] for s in rep["scenarios"]]
    for n in ("nadir_selfcal", "precal_fixed", "precal_prior", "selfcal_obliques", "selfcal_cross_strips", "selfcal_rtk"):
        assert n in names
    for s in rep["scenarios"]:
        assert np.isfinite(s["z_rmse_m"]) and s["z_rmse_m"] > 0
        assert np.isclose(s["dome_percent_of_height"], 100 * s["dome_amplitude_m"] / s["height_m"])
    law = rep["dome_law"]
    assert law and all({"dk1", "width_m", "height_m", "predicted_m", "measured_m"} <= set(e) for e in law)
    assert len({e["geometry"] for e in law}) >= 3 and len({e["dk1"] for e in law}) >= 4  # a sweep
    for e in law:
        assert np.isclose(e["predicted_m"], e["dk1"] * e["width_m"] ** 2 / (4 * e["height_m"]))
        assert np.sign(e["measured_m"]) == np.sign(e["dk1"])
        if "obliques" not in e["geometry"]:  # the law is for near-vertical imaging
            assert abs(e["measured_m"] / e["predicted_m"] - 1) < 0.15
    assert (out / "report.md").read_text().startswith("# ")
    for png in ("flight_plan.png", "dome_heatmap.png", "checkpoint_rmse.png", "intrinsics_error.png", "dome_law.png"):
        assert (out / png).stat().st_size > 1000
    assert (out / "block_colmap" / "cameras.txt").is_file()
    assert (out / "control_points.txt").is_file()
