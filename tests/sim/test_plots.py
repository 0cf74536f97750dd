"""The simulator's figures are written from plain numbers (issue 16: labelled, shared scales)."""

from __future__ import annotations

import numpy as np

from jaxcal.report import plots


def _grid(k=5, half=90.0):
    g = np.linspace(-half, half, k)
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(k * k)])


def test_heat_maps_share_one_scale_per_group_and_saturate_an_outlier(tmp_path):
    xyz = _grid()
    r2 = (xyz[:, :2] ** 2).sum(1)
    res = [{"name": "a", "check_xyz": xyz, "dz": 0.03 * (1 - r2 / r2.max()), "dome_amplitude_m": 0.03,
            "dome_amplitude_se_m": 0.01, "dome_shape": "dome", "draws": 4, "group": "scenarios"},
           {"name": "offset", "check_xyz": xyz, "dz": np.full(25, -0.33), "dome_amplitude_m": 0.0,
            "group": "scenarios"},
           {"name": "law", "check_xyz": xyz[:20], "dz": 0.8 * (1 - r2[:20] / r2.max()), "dome_amplitude_m": 0.8,
            "group": "dome law"}]
    for shared in (True, False):
        p = plots.plot_dome_heatmaps(res, tmp_path / f"h{shared}.png", shared_scale=shared)
        assert p.stat().st_size > 1000
    assert plots._clip_limit([30.0, 330.0]) is None  # too few to call one an outlier
    assert np.isclose(plots._clip_limit([30.0, 40.0, 330.0]), 52.0)
    assert plots._clip_limit([30.0, 40.0, 60.0]) is None


def test_rmse_bars_intrinsics_errors_and_dome_law_sweep_write_pngs(tmp_path):
    names = ["a", "b", "c"]
    assert plots.plot_rmse_bars(names, [0.06, 0.012, 0.33], [0.02, 0.015, 0.017], tmp_path / "r.png",
                                z_sigma_m=[0.13, None, 0.016], z_std_m=[0.01, 0.002, 0.001]).stat().st_size > 1000
    err = [{"fx": 14.7, "k1": -4e-4}, {"fx": -0.2, "k1": 2.5e-4}, {"fx": 0.7, "k1": -2.7e-4}]
    sig = [{"fx": 25.0, "k1": 1.2e-3}, {}, {"fx": 0.5, "k1": 3e-4}]
    assert plots.plot_intrinsics_errors(names, err, tmp_path / "i.png", sigmas=sig).stat().st_size > 1000
    law = [{"dk1": d, "width_m": 200.0, "height_m": 100.0, "predicted_m": d * 100.0, "measured_m": f * d * 100.0,
            "geometry": g} for d in (-0.005, -0.0025, 0.0025, 0.005) for g, f in (("nadir", 1.02), ("obliques", 0.62))]
    assert plots.plot_dome_law(law, tmp_path / "l.png").stat().st_size > 1000
