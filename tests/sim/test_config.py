"""TOML scenario files and the simulate/demo command-line errors."""

from pathlib import Path

import pytest

from jaxcal.sim.config import load_suite

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "scenario.toml"


def test_the_commented_example_loads_with_defaults_merged():
    s = load_suite(EXAMPLE)
    names = [x.name for x in s.scenarios]
    assert names == ["nadir_selfcal", "selfcal_obliques", "selfcal_rtk", "precal_fixed_f_drift"]
    obl = s.scenarios[1]
    assert obl.design.oblique_every == 4 and obl.design.height_m == 100.0
    assert obl.design.terrain.kind == "undulating"
    assert s.scenarios[0].noise.position_sigma_m == 3.0
    assert s.scenarios[2].noise.position_sigma_m == 0.025
    assert [d.dk1 for d in s.dome_law] == [0.005, -0.005]
    assert all(d.calibration == "dk1_fixed" for d in s.dome_law)
    assert s.session.num_images == 16


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_an_unknown_key_names_the_table_and_the_valid_keys(tmp_path):
    p = _write(tmp_path, '[[scenario]]\nname = "a"\n[scenario.block]\nwidht_m = 3\n')
    with pytest.raises(ValueError, match=r"scenario\[0\]\.block: unknown key\(s\) \['widht_m'\].*width_m"):
        load_suite(p)


def test_a_scenario_without_a_name_is_refused(tmp_path):
    with pytest.raises(ValueError, match="needs a name"):
        load_suite(_write(tmp_path, "[[scenario]]\ncalibration = 'self'\n"))


def test_a_bad_calibration_mode_lists_the_modes(tmp_path):
    with pytest.raises(ValueError, match="precal_prior"):
        load_suite(_write(tmp_path, "[[scenario]]\nname = 'x'\ncalibration = 'magic'\n"))


def test_invalid_toml_names_the_file(tmp_path):
    with pytest.raises(ValueError, match="s.toml: not valid TOML"):
        load_suite(_write(tmp_path, "[[scenario]\n"))


def test_duplicate_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="repeated"):
        load_suite(_write(tmp_path, "[[scenario]]\nname='a'\n[[scenario]]\nname='a'\n"))


def test_simulate_with_a_bad_config_exits_2_with_one_line(tmp_path, capsys):
    from jaxcal.cli import main

    rc = main(["simulate", "--config", str(_write(tmp_path, "[[scenario]]\nname='a'\nfoo=1\n")),
               "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown key(s) ['foo']" in err and "Traceback" not in err


def test_demo_refuses_a_non_empty_out_dir_without_overwrite(tmp_path, capsys):
    from jaxcal.cli import main

    (tmp_path / "keep.txt").write_text("x")
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").read_text() == "x"


@pytest.mark.slow
def test_simulate_runs_a_tiny_scenario_file_end_to_end(tmp_path):
    import json

    from jaxcal.cli import main

    cfg = _write(tmp_path, """
title = "tiny"
[defaults.block]
width_m = 120.0
length_m = 120.0
height_m = 80.0
num_tie_points = 250
check_per_side = 4
[[scenario]]
name = "self"
[[dome_law]]
name = "law"
dk1 = 0.005
""")
    out = tmp_path / "out"
    assert main(["simulate", "--config", str(cfg), "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert [s["name"] for s in rep["scenarios"]] == ["self"]
    e = rep["dome_law"][0]
    assert abs(e["measured_m"] / e["predicted_m"] - 1) < 0.15
    assert (out / "dome_heatmap.png").is_file() and (out / "report.md").is_file()
