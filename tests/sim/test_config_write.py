"""`sim.config.scenario_toml` writes a scenario file that `load_suite` reads back into an equal
Scenario (every field, nested block/terrain/camera/noise tables, none/rtk position priors)."""

from jaxcal.sim.config import load_suite, scenario_toml
from jaxcal.sim.dome import demo_suite


def test_every_demo_scenario_round_trips(tmp_path):
    for k, sc in enumerate(demo_suite().scenarios + demo_suite().dome_law):
        p = tmp_path / f"s{k}.toml"
        p.write_text(scenario_toml(sc, title=f"round trip {k}", comment="a comment\nover two lines"))
        back = load_suite(p).scenarios[0]
        assert back == sc, (sc.name, back, sc)
