"""The real Boruszyn kite-aerial block (../shared/data/uav_boruszyn_kap): images -> SfM -> GCPs
with leave-one-out, as a user runs it. The GCP file's known faults must be found: pixels measured
on half-size images, observations in 5 absent images, one GCP with two heights, one GCP in a
single present image (see its PROVENANCE.md and issue 11)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jaxcal.cli import main as cli

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "uav_boruszyn_kap"


@pytest.mark.slow
@pytest.mark.colmap
def test_boruszyn_sfm_with_gcps_and_leave_one_out(tmp_path):
    if not (DATA / "images").is_dir():
        pytest.skip(f"{DATA} is missing")
    out = tmp_path / "sfm"
    assert cli(["sfm", str(DATA / "images"), "--gcp", str(DATA / "gcp_list.txt"), "--check-loo",
                "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["images_total"] == 28 and rep["images_registered"] >= 26
    assert rep["crs"] == "EPSG:2180"
    diag = rep["control_diagnosis"]
    assert diag["pixel_convention"] == "scaled x2"
    assert len(diag["skipped"]) == 9
    assert sorted(diag["usable"]) == ["gcp1", "gcp2", "gcp5", "gcp6"]
    assert any("heights 70.0" in w for w in rep["warnings"])
    assert len(rep["leave_one_out"]) == 4 and rep["check_rmse_source"] == "leave-one-out"
    assert all(v is not None for v in rep["check_rmse_m"].values())
    # no control point keeps an image residual above 5x its marker sigma unless it is
    # reported rejected (the robust loss no longer hides a marker: it is tested)
    ms = next(c["sigma_estimated"] for c in rep["variance_components"] if c["group"] == "marker")
    for r in rep["control"]:
        assert r["status"] in ("gcp", "2d", "check", "rejected")
        for m in r["markers"]:
            assert m["residual_px"] <= 5 * ms or m["status"] == "rejected", (r["name"], m)
    # the file's 5 cm are placeholders (ODM carries no accuracy): the GCP sigmas are estimated
    # or, where the four GCPs cannot determine them, taken from their rays' similarity fit
    assert rep["gcp_accuracy"] == "estimate"
    gz = {c["group"]: c for c in rep["variance_components"]}
    assert gz["gcp_xy"]["sigma_estimated"] > 0.5 and gz["gcp_z"]["sigma_estimated"] > 0.5
    md = (out / "report.md").read_text().splitlines()
    assert md[2].startswith("**Datum:** 4 GCPs")
