"""`jaxcal sfm`: EXIF camera prior and the end-to-end pipeline on the Brighton Beach UAV block."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jaxcal.io.exif import read_exif_prior

UAV = Path("/work/shared/data/uav_brighton_beach/images")
needs_uav = pytest.mark.skipif(not UAV.is_dir(), reason="shared UAV images not mounted")


@needs_uav
def test_exif_prior_gives_focal_from_mm_and_sensor_width_and_gps():
    p = read_exif_prior(UAV / "DJI_0018.JPG")
    assert (p.width, p.height, p.model) == (4000, 2250, "FC300S")
    # PROVENANCE.md: 3.61 mm on a 6.17 mm wide 1/2.3" sensor, 4000 px wide -> ~2340 px
    assert p.focal_source == "sensor_table"
    assert p.focal_px == pytest.approx(3.61 / 6.17 * 4000, rel=1e-12)
    assert 46.84228 - 1e-4 < p.lat_deg < 46.84304 + 1e-4
    assert -91.99456 - 1e-4 < p.lon_deg < -91.99346 + 1e-4
    assert 198.0 < p.alt_m < 199.0


@pytest.mark.slow
@needs_uav
def test_sfm_registers_the_uav_block_and_adjusts_it(tmp_path):
    import pycolmap

    from jaxcal.cli import main

    out = tmp_path / "sfm"
    assert main(["sfm", str(UAV), "--out", str(out), "--max-size", "800", "--max-features", "1500",
                 "--threads", "2"]) == 0
    rep = json.loads((out / "sfm.json").read_text())
    assert rep["images_total"] == 18 and rep["images_registered"] >= 15
    assert rep["points"] > 500 and rep["rms_px_colmap"] < 2.5 and rep["rms_px_jaxcal"] < 2.5
    assert rep["camera_prior"]["source"] == "sensor_table"
    rec = pycolmap.Reconstruction(str(out / "model"))
    assert rec.num_reg_images() == rep["images_registered"]
