"""examples/02_checkerboard_precalibration.py runs (--quick) and prints the jaxcal vs cv2 table."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "02_checkerboard_precalibration.py"


@pytest.mark.opencv
def test_example_02_quick_prints_matching_jaxcal_and_cv2_rms(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("example02", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--synthetic", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = [s for s in out.splitlines() if s.startswith("RMS")][0]
    jax_rms = float(line.split("jaxcal ")[1].split(" px")[0])
    cv_rms = float(line.split("cv2 ")[1].split(" px")[0])
    assert abs(jax_rms / cv_rms - 1) < 1e-3
    assert (tmp_path / "calibration.json").is_file()
