"""`jaxcal models [--json]`: every registered model with its parameter names in order."""

from __future__ import annotations

import json
import subprocess
import sys

from jaxcal.camera import list_models
from jaxcal.cli import main

COLMAP_18 = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE",
             "FULL_OPENCV", "FOV", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "THIN_PRISM_FISHEYE",
             "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_DIVISION", "DIVISION", "SIMPLE_FISHEYE",
             "FISHEYE", "EUCM", "EQUIRECTANGULAR"}


def test_models_json_lists_every_model_with_its_parameters_in_order(capsys):
    assert main(["models", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in listed] == [m.name for m in list_models()]
    by_name = {d["name"]: d["params"] for d in listed}
    assert COLMAP_18 <= set(by_name)
    assert {"OPENCV_FULL14", "METASHAPE_FRAME", "BAL"} <= set(by_name)
    assert by_name["OPENCV"] == ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]
    assert by_name["RAD_TAN_THIN_PRISM_FISHEYE"][4:] == ["k0", "k1", "k2", "k3", "k4", "k5",
                                                         "p0", "p1", "s0", "s1", "s2", "s3"]
    assert by_name["EQUIRECTANGULAR"] == ["w", "h"]


def test_models_json_matches_pycolmap_params_info(capsys):
    import pycolmap

    main(["models", "--json"])
    by_name = {d["name"]: d["params"] for d in json.loads(capsys.readouterr().out)}
    for name in COLMAP_18:
        info = pycolmap.Camera(model=name, width=10, height=10).params_info
        assert by_name[name] == [s.strip() for s in info.split(",")], name


def test_models_plain_text_prints_one_line_per_model(capsys):
    assert main(["models"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(list_models())
    assert lines[[m.name for m in list_models()].index("OPENCV")].split() == [
        "OPENCV", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]


def test_console_script_models_json_runs():
    out = subprocess.run([sys.executable, "-m", "jaxcal", "models", "--json"], capture_output=True,
                         text=True, timeout=120, check=True)
    assert {d["name"] for d in json.loads(out.stdout)} >= COLMAP_18
