"""Every sentence of the simulator's report.md states only what its numbers meet (issue 16):
each is built here from numbers on both sides of its condition."""

from __future__ import annotations

import numpy as np

from jaxcal.sim.dome import dome_significance
from jaxcal.sim.report import block_warnings, dome_text, key_results, markdown


def _s(name, z, z_sigma=None, trials=1, **kw):
    s = {"name": name, "description": "", "z_rmse_m": z, "xy_rmse_m": 0.01, "z_mean_m": 0.0,
         "z_sigma_posterior_m": z_sigma, "num_images": 45, "num_oblique": 0, "height_m": 100.0,
         "width_m": 200.0, "dome_amplitude_m": 0.001, "dome_amplitude_se_m": None, "dome_shape": "dome",
         "dome_percent_of_height": 0.001, "corr_f_k1": None, "corr_k1_k2": None, "rms_px": 0.6,
         "intrinsics_error": {"fx": 0.1}, "intrinsics_sigma": {}}
    if trials > 1:
        s["monte_carlo"] = {"trials": trials}
    s.update(kw)
    return s


def _rep(scenarios, law=(), law_scenarios=()):
    return {"title": "t", "scenarios": list(scenarios), "dome_law": list(law),
            "dome_law_scenarios": list(law_scenarios), "findings": {"x": 1.0}}


def _line(lines, start):
    found = [x for x in lines if x.startswith(start)]
    assert len(found) == 1, lines
    return found[0]


def test_cross_strips_sentence_says_little_difference_only_when_the_expected_ratio_is_small():
    # the demo --quick case: realised ratio 4.0 (one draw), expected 1.2
    lines = key_results(_rep([_s("nadir_selfcal", 0.0618, 0.132), _s("selfcal_cross_strips", 0.0155, 0.114)]))
    t = _line(lines, "- Cross strips")
    assert "little help" not in t
    assert "no clear difference" in t and "as expected" in t
    assert "while the realised errors show `selfcal_cross_strips` 4.0 times more accurate" in t
    assert "1 noise draw" in t
    # the other side: expected and realised both clearly better
    lines = key_results(_rep([_s("nadir_selfcal", 0.06, 0.12, trials=8),
                              _s("selfcal_cross_strips", 0.02, 0.04, trials=8)]))
    t = _line(lines, "- Cross strips")
    assert "`selfcal_cross_strips` 3.0 times more accurate as expected, and the realised errors agree" in t
    assert "8 noise draws" in t and "no clear difference" not in t


def test_a_comparison_without_posterior_sigmas_is_called_realised():
    t = _line(key_results(_rep([_s("nadir_selfcal", 0.02), _s("selfcal_obliques", 0.035)])), "- Obliques")
    assert "realised, `selfcal_obliques` 1.8 times less accurate" in t


def _law(dk1, pred, meas, name=None):
    return {"name": name or f"dk1_{dk1:+g}", "dk1": dk1, "width_m": 200.0, "height_m": 100.0,
            "predicted_m": pred, "measured_m": meas, "ratio": meas / pred}


def test_dome_law_sentence_agrees_only_within_tolerance_and_states_shapes_that_occurred():
    t = _line(key_results(_rep([], [_law(0.005, 0.5, 0.503), _law(-0.005, -0.5, -0.514)])), "- Dome law")
    assert "agree with the prediction within 2.8 %" in t
    assert "a dome for every dk1 > 0" in t and "a bowl for every dk1 < 0" in t
    # both measured domes (the height_m = 5000 case), far from the prediction
    t = _line(key_results(_rep([], [_law(0.005, 0.01, 6.96), _law(-0.005, -0.01, 3.1)])), "- Dome law")
    assert "agree" not in t and "deviate from the prediction by up to 69500 %" in t
    assert "bowl for every" not in t and "the sign does not follow dk1 for `dk1_-0.005` (dk1 -0.005: dome)" in t
    # only positive dk1: no claim about dk1 < 0
    t = _line(key_results(_rep([], [_law(0.005, 0.5, 0.49)])), "- Dome law")
    assert "a dome for every dk1 > 0" in t and "dk1 < 0" not in t


def test_a_degenerate_block_gets_a_warning_instead_of_findings():
    law_sc = [_s(f"dk1_{d:+g}", 7.0, z_sigma=4.0, num_images=4, height_m=5000.0, calibration="dk1_fixed", dk1=d)
              for d in (0.005, -0.005)]
    rep = _rep([], [_law(0.005, 0.01, 6.96), _law(-0.005, -0.01, 3.1)], law_sc)
    assert not any(x.startswith("- Dome law") for x in key_results(rep))
    w = block_warnings(law_sc[0])
    assert len(w) == 2 and "4 images" in w[0] and "predicts 10.0 mm at H = 5000 m" in w[1]
    # each condition on its own, both sides: 3 sigmas of 3.3 mm < 10 mm predicted < 3 x 3.4 mm
    ok = {**law_sc[0], "num_images": 6, "z_sigma_posterior_m": 0.0033}
    assert block_warnings(ok) == []
    assert "not measurable" in block_warnings({**ok, "z_sigma_posterior_m": 0.0034})[0]
    assert "4 images" in block_warnings({**ok, "num_images": 4})[0]
    assert "did not finish" in block_warnings({**ok, "rms_px": float("nan")})[0]
    md = markdown(rep, {})
    assert "## Warnings" in md and "4 images" in md and "within" not in md.split("## Key results")[-1]
    # the other side: a normal block has no warning
    assert block_warnings(_s("ok", 0.01, z_sigma=0.02)) == []
    assert "## Warnings" not in markdown(_rep([_s("ok", 0.01, z_sigma=0.02)]), {})


def test_drift_sentence_says_where_the_focal_error_goes():
    # weak control: mean Z small against H df/f = 400 mm -> the camera heights absorb it
    a = _s("precal_fixed_f_drift", 0.0133, precal_focal_error=0.004, z_mean_m=0.0062)
    t = _line(key_results(_rep([a, _s("selfcal_obliques", 0.0133)])), "- Pre-calibration with f off")
    assert "the camera heights absorb the error" in t and "shifts the terrain" not in t
    assert "no clear difference" in t
    # RTK: mean Z close to H df/f -> the terrain shifts
    a = _s("precal_fixed_f_drift_rtk", 0.331, precal_focal_error=0.004, z_mean_m=-0.331)
    t = _line(key_results(_rep([a, _s("selfcal_obliques_rtk", 0.0125)])), "- Pre-calibration with f off")
    assert "the error shifts the terrain" in t and "absorb" not in t
    assert "`selfcal_obliques_rtk` 26.5 times more accurate" in t


def test_dome_is_called_not_significant_within_two_standard_errors():
    noisy = [0.10, -0.03, 0.01]  # mean +27 mm, std 66 mm: the nadir_selfcal, +26.4 +- 65.6 mm
    d = dome_significance(noisy)
    assert d["dome_shape"] == "not significant" and d["dome_significant"] is False
    assert abs(d["dome_amplitude_m"]) <= 2 * d["dome_amplitude_se_m"]
    d = dome_significance([0.100, 0.104, 0.098, 0.102])
    assert d["dome_shape"] == "dome" and d["dome_significant"] is True
    assert np.isclose(d["dome_amplitude_m"], 0.101)
    assert np.isclose(d["dome_amplitude_se_m"], np.std([0.100, 0.104, 0.098, 0.102], ddof=1) / 2)
    assert dome_significance([-0.1, -0.11, -0.09])["dome_shape"] == "bowl"
    one = dome_significance([0.05])
    assert one["dome_amplitude_se_m"] is None and one["dome_significant"] is None
    assert dome_text({**one, "dome_shape": "dome"}) == "+50.0 mm (dome, 1 draw)"
    assert dome_text({"dome_amplitude_m": 0.0012, "dome_amplitude_se_m": 0.004,
                      "dome_shape": "not significant"}) == "+1.2 +- 4.0 mm (not significant)"


def test_dome_law_sentence_judges_each_geometry_on_its_own():
    nadir = [{**_law(0.005, 0.5, 0.503), "geometry": "nadir"}, {**_law(-0.005, -0.5, -0.51), "geometry": "nadir"}]
    obl = [{**_law(0.005, 0.5, 0.31, "dk1_+0.005_obliques"), "geometry": "nadir + obliques"}]
    t = _line(key_results(_rep([], nadir + obl)), "- Dome law")
    assert "nadir: measured amplitudes agree with the prediction within 2.0 %" in t
    assert "nadir + obliques: measured amplitudes deviate from the prediction by up to 38 %" in t
    assert "`dk1_+0.005_obliques`" in t
