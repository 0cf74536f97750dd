"""The literature suite: its statistics and verdicts on made-up Monte Carlo results (fast), the
command's bad input, and (slow) each finding's status on the real scenario files, so that a
simulator change that breaks a reproduced finding fails."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from jaxcal.sim import literature as L


@dataclasses.dataclass
class FakeScenario:
    design: object = None


@dataclasses.dataclass
class Fake:
    """What the checks read of a ScenarioResult: per-trial metrics and the summary."""

    trial_metrics: list
    metrics: dict
    scenario: object = dataclasses.field(default_factory=FakeScenario)


def fake(z_rmse, z_mean=None, dome=0.0):
    z_mean = [0.0] * len(z_rmse) if z_mean is None else z_mean
    trials = [{"z_rmse_m": z, "z_mean_m": m} for z, m in zip(z_rmse, z_mean, strict=True)]
    return Fake(trials, {"dome_amplitude_m": dome, "dome_shape": "dome", "dome_significant": True})


def test_rmse_ratio_is_the_pooled_ratio_with_a_delta_method_error():
    rng = np.random.default_rng(0)
    a = fake(list(0.10 + 0.01 * rng.standard_normal(8)))
    b = fake(list(0.30 + 0.03 * rng.standard_normal(8)))
    c = L.rmse_ratio(a, b)
    ma, mb = L.trial_values(a) ** 2, L.trial_values(b) ** 2
    assert c["ratio"] == pytest.approx(np.sqrt(ma.mean() / mb.mean()))
    assert c["significant"] is True
    # the same numbers on both sides: ratio 1, not significant
    same = L.rmse_ratio(a, a)
    assert same["ratio"] == pytest.approx(1.0) and same["significant"] is False
    # the delta-method SE of log(ratio) against a bootstrap of the trials
    boot = [np.log(np.sqrt(rng.choice(ma, 8).mean() / rng.choice(mb, 8).mean())) for _ in range(4000)]
    assert c["se_log"] == pytest.approx(np.std(boot), rel=0.25)
    assert L.rmse_ratio(fake([0.1]), b)["significant"] is None  # one trial: no claim


def test_random_part_removes_the_block_mean():
    r = fake([0.5, 0.5], z_mean=[0.3, -0.3])
    assert L.random_part(r) == pytest.approx(0.4)


def test_a_check_passes_only_when_the_difference_is_significant_and_large_enough():
    res = {"a": fake([0.10, 0.11, 0.09, 0.10]), "b": fake([0.30, 0.33, 0.29, 0.31]),
           "c": fake([0.12, 0.08, 0.15, 0.06])}
    assert L.lower(res, "a", "b", "x").passed
    assert not L.lower(res, "a", "b", "x", factor=4.0).passed  # 3x lower is not 4x
    assert not L.lower(res, "c", "a", "x").passed  # not significant
    assert not L.lower(res, "b", "a", "x").passed  # the other way round
    assert "ratio 0.33" in L.lower(res, "a", "b", "x").text


def test_status_counts_the_checks():
    ok, bad = L.Check("a", True, ""), L.Check("b", False, "")
    assert L.status_of([ok, ok]) == "reproduced"
    assert L.status_of([ok, bad]) == "partly"
    assert L.status_of([bad]) == "not"


def test_f1_verdicts_from_made_up_numbers():
    # tilt and both extra patterns help, and two heights help less than the tilt: reproduced
    r = {"nadir": fake([0.25, 0.24, 0.26, 0.25]), "tilt_5deg": fake([0.03, 0.035, 0.032, 0.031]),
         "two_patterns": fake([0.05, 0.055, 0.05, 0.052]), "two_heights": fake([0.06, 0.065, 0.06, 0.062])}
    checks, metrics = L._f1(r, [])
    assert L.status_of(checks) == "reproduced"
    assert metrics["z_rmse_nadir_m"] == pytest.approx(L.pooled(r["nadir"]))
    # two heights better than the tilt (what the issue saw: 23 vs 33 mm): partly
    r["two_heights"] = fake([0.023, 0.022, 0.024, 0.023])
    checks, _ = L._f1(r, [])
    assert L.status_of(checks) == "partly" and not checks[-1].passed


def test_every_finding_has_its_scenario_file_and_a_unique_id():
    ids = [f.id for f in L.FINDINGS]
    assert len(ids) == len(set(ids)) >= 7
    from jaxcal.sim.config import load_suite

    for f in L.FINDINGS:
        suite = load_suite(L.scenarios_dir() / f.scenario_file)
        names = {s.name for s in suite.scenarios}
        for loc in f.locate:
            assert loc.base in names and loc.against in names


def test_select_names_the_valid_ids():
    assert L.select("1,dome_law")[1].id == "dome_law"
    with pytest.raises(ValueError, match="valid: james_robson_2014"):
        L.select("nonsense")


def test_cli_bad_input(tmp_path, capsys):
    from jaxcal.cli import main

    assert main(["literature", "--out", str(tmp_path / "o"), "--only", "f9"]) == 2
    assert "unknown finding 'f9'" in capsys.readouterr().err
    assert main(["literature", "--out", str(tmp_path / "o"), "--scenarios", str(tmp_path)]) == 2
    assert "not found in" in capsys.readouterr().err
    assert main(["literature", "--out", str(tmp_path / "o"), "--trials", "1"]) == 2


EXPECTED = json.loads((L.scenarios_dir() / "expected_status.json").read_text()) \
    if (L.scenarios_dir() / "expected_status.json").is_file() else {}


@pytest.mark.slow
@pytest.mark.parametrize("fid", sorted(EXPECTED))
def test_finding_status_holds(fid, tmp_path):
    """The status recorded by the last full run (examples/literature/expected_status.json):
    a reproduced finding must stay reproduced, a failed one must not silently change."""
    f = L.select(fid)[0]
    e = L.run_finding(f, locate=False)
    assert e["status"] == EXPECTED[fid], [c["text"] for c in e["checks"]]


def test_locate_says_where_a_failed_claim_holds(monkeypatch):
    """A made-up sweep: the varied scenario's error falls with the setting; the claim (varied
    worse than the reference) holds significantly at the small values only."""
    import jaxcal.sim.dome as dome
    from jaxcal.sim.config import load_suite

    suite = load_suite(L.scenarios_dir() / "f1_james_robson_2014.toml")
    z_at = {105.0: 0.06, 110.0: 0.041, 120.0: 0.02}
    spread = np.array([0.97, 1.0, 1.03, 1.0])

    def fake_run(sc, progress=None):
        return fake(list(z_at[sc.design.second_height_m] * spread))

    monkeypatch.setattr(dome, "run_scenario", fake_run)
    results = {"two_heights": fake(list(0.023 * spread)), "tilt_5deg": fake(list(0.04 * spread))}
    loc = L.FINDINGS[0].locate[0]
    out = L._run_locate(loc, suite, results, lambda m: None, None)
    assert out["holds_at"] == [105.0]
    assert [r["value"] for r in out["rows"]] == [105.0, 110.0, 120.0, 140.0]
    assert "not distinguishable at [110.0]" in out["text"]
