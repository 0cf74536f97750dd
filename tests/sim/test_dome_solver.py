"""Dome-effect experiments through jaxcal's solver: the dome law, what breaks the k1/dome
ambiguity, pre- vs self-calibration, and an honest posterior covariance (Monte Carlo)."""

import numpy as np
import pytest

from jaxcal.report.metrics import predicted_dome_m
from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, Terrain
from jaxcal.sim.dome import Suite, dome_law_entry, run_scenario, run_suite

TINY = BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=300, check_per_side=5)


def test_dome_law_sign_and_size_on_a_tiny_block():
    """k1 held at k1 + dk1 with corner GCPs only: the fitted dome matches dk1 D^2 / (4 H)."""
    for dk1 in (0.005, -0.005):
        r = run_scenario(Scenario("law", design=TINY, calibration="dk1_fixed", dk1=dk1))
        e = dome_law_entry(r)
        assert np.sign(e["measured_m"]) == np.sign(dk1)
        assert abs(e["measured_m"] / e["predicted_m"] - 1) < 0.15, e


@pytest.mark.slow
@pytest.mark.parametrize("width_m,height_m", [(200.0, 100.0), (150.0, 60.0)])
def test_dome_law_holds_within_15_percent_and_flips_sign(width_m, height_m):
    d = BlockDesign(width_m=width_m, length_m=width_m, height_m=height_m, num_tie_points=600)
    for dk1 in (0.004, -0.004):
        r = run_scenario(Scenario("law", design=d, noise=NoiseSpec(sigma_px=0.5), calibration="dk1_fixed", dk1=dk1))
        e = dome_law_entry(r)
        print(f"dome law D={width_m} H={height_m} dk1={dk1:+g}: predicted {e['predicted_m']:+.4f} m, "
              f"measured {e['measured_m']:+.4f} m, ratio {e['ratio']:.3f}")
        assert np.isclose(e["predicted_m"], predicted_dome_m(dk1, width_m, height_m))
        assert np.sign(e["measured_m"]) == np.sign(dk1)  # dk1 > 0 (k1 over-estimated) -> dome
        assert abs(e["ratio"] - 1) < 0.15


BASE = BlockDesign(width_m=200.0, length_m=200.0, height_m=100.0, num_tie_points=500,
                   terrain=Terrain(kind="undulating", amplitude_m=4.0, wavelength_m=260.0))
OBL = BASE.replace(oblique_every=4, oblique_tilt_deg=30.0)
WEAK = NoiseSpec(sigma_px=0.5, position_sigma_m=3.0)
RTK = NoiseSpec(sigma_px=0.5, position_sigma_m=0.025)


@pytest.fixture(scope="module")
def comparison():
    S = lambda *a, **k: Scenario(*a, mc_method="loop", **k)  # noqa: E731
    n = 6
    scen = (S("nadir_selfcal", "", BASE, WEAK, "self", trials=n),
            S("selfcal_obliques", "", OBL, WEAK, "self", trials=n),
            S("selfcal_rtk", "", BASE, RTK, "self", trials=n),
            S("precal_fixed", "", BASE, WEAK, "precal_fixed", trials=n),
            S("selfcal_obliques_rtk", "", OBL, RTK, "self", trials=3),
            S("precal_fixed_f_drift_rtk", "", BASE, RTK, "precal_fixed", precal_focal_error=0.004, trials=3),
            S("nadir_selfcal_gcp_only", "", BASE, NoiseSpec(sigma_px=0.5), "self"),
            S("selfcal_obliques_gcp_only", "", OBL, NoiseSpec(sigma_px=0.5), "self"))
    out = run_suite(Suite("test", scen), progress=print)
    return {s["name"]: s for s in out["report"]["scenarios"]}, out["report"]["findings"]


@pytest.mark.slow
def test_obliques_and_rtk_shrink_the_nadir_selfcal_height_error(comparison):
    s, f = comparison
    print({k: v for k, v in f.items() if "ratio" in k})
    n_obl = s["selfcal_obliques"]["num_oblique"] / s["selfcal_obliques"]["num_images"]
    assert n_obl >= 0.10
    # expected (posterior) and realised (Monte Carlo, pooled) check-point Z RMSE
    assert f["z_sigma_ratio_nadir_selfcal_over_obliques"] > 2.0
    assert f["z_sigma_ratio_nadir_selfcal_over_rtk"] > 2.0
    assert f["z_rmse_ratio_nadir_selfcal_over_obliques"] > 1.5
    assert f["z_rmse_ratio_nadir_selfcal_over_rtk"] > 1.5


@pytest.mark.slow
def test_in_nadir_selfcal_the_dome_follows_the_k1_error_and_obliques_decorrelate(comparison):
    s, _ = comparison
    nadir, obl = s["nadir_selfcal"], s["selfcal_obliques"]
    print("corr f-k1 nadir", nadir["corr_f_k1"], "obliques", obl["corr_f_k1"],
          "corr k1-k2", nadir["corr_k1_k2"], obl["corr_k1_k2"],
          "corr(k1 error, dome) over trials", nadir["monte_carlo"]["corr_k1_error_dome"],
          obl["monte_carlo"]["corr_k1_error_dome"])
    assert abs(nadir["corr_f_k1"]) > abs(obl["corr_f_k1"])
    # without any camera-position prior f is only fixed through the terrain relief: f and k1
    # move together (|rho| > 0.9) in the nadir block, not with obliques
    g_nadir, g_obl = s["nadir_selfcal_gcp_only"], s["selfcal_obliques_gcp_only"]
    print("corr f-k1 corner GCPs only: nadir", g_nadir["corr_f_k1"], "obliques", g_obl["corr_f_k1"])
    assert abs(g_nadir["corr_f_k1"]) > 0.9 > 0.5 > abs(g_obl["corr_f_k1"])
    assert nadir["monte_carlo"]["corr_k1_error_dome"] > 0.9  # the dome law at work
    assert nadir["intrinsics_sigma"]["k1"] > 3 * obl["intrinsics_sigma"]["k1"]


@pytest.mark.slow
def test_good_precal_beats_nadir_selfcal_and_drifted_precal_loses_to_obliques(comparison):
    s, f = comparison
    print("precal", s["precal_fixed"]["z_rmse_m"], "nadir", s["nadir_selfcal"]["z_rmse_m"],
          "drift+rtk", s["precal_fixed_f_drift_rtk"]["z_rmse_m"], "obl+rtk", s["selfcal_obliques_rtk"]["z_rmse_m"])
    assert s["precal_fixed"]["z_rmse_m"] < s["nadir_selfcal"]["z_rmse_m"]
    assert f["z_rmse_ratio_precal_drift_rtk_over_obliques_rtk"] > 3.0


@pytest.mark.slow
def test_monte_carlo_scatter_of_checkpoint_heights_matches_the_posterior_sigma():
    """Batched Monte Carlo (32 trials on one shared linearisation): the std of each check point's
    height error over trials, RMS over points, is within 20 % of the solver's posterior sigma."""
    d = BlockDesign(width_m=160.0, length_m=160.0, height_m=80.0, num_tie_points=400, oblique_every=4)
    sc = Scenario("mc", design=d, noise=RTK, calibration="self", trials=32, mc_method="batched")
    r = run_scenario(sc, progress=print)
    mc = r.metrics["monte_carlo"]
    ratio = mc["z_scatter_m"] / r.metrics["z_sigma_posterior_m"]
    print(f"Z scatter {mc['z_scatter_m']:.4f} m vs posterior sigma {r.metrics['z_sigma_posterior_m']:.4f} m: "
          f"ratio {ratio:.3f}; sigma0 {r.metrics['sigma0']:.3f}; method {mc['method']}")
    assert mc["method"] == "batched" and mc["fallback_trials"] == 0
    assert abs(ratio - 1) < 0.2


@pytest.mark.slow
def test_shared_structure_holds_intrinsics_as_a_separate_compile_does():
    """The demo shares one compiled solve per block (free/fixed are masks; the scenarios
    without a prior carry a zero-information one); a held camera comes back exactly and the
    check-point errors equal those of a solve without the prior term."""
    sc = Scenario("fixed", design=TINY, calibration="dk1_fixed", dk1=0.003)
    a = run_scenario(sc)
    b = run_scenario(sc.replace(shared_structure=False))
    np.testing.assert_allclose(a.check_errors, b.check_errors, atol=1e-9)
    assert a.metrics["intrinsics_error"]["k1"] == b.metrics["intrinsics_error"]["k1"]
    assert abs(a.metrics["intrinsics_error"]["k1"] - 0.003) < 1e-15
