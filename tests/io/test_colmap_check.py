"""`jaxcal colmap-check`: jaxcal's adjustment agrees with pycolmap.bundle_adjustment (Ceres)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from jaxcal.cli import main  # noqa: E402
from jaxcal.validate.colmap import crosscheck, s_transform  # noqa: E402
from jaxcal.io.colmap import read_colmap  # noqa: E402

CUP = Path(__file__).parents[1] / "data" / "colmap" / "cup"
CONTRACT = {"name", "jaxcal", "colmap", "difference", "tolerance", "pass"}


def _noisy_synthetic(tmp: Path, model: str, params) -> Path:
    opts = pycolmap.SyntheticDatasetOptions(
        num_rigs=2, num_cameras_per_rig=1, num_frames_per_rig=5, num_points3D=120,
        camera_model_id=getattr(pycolmap.CameraModelId, model), camera_params=list(params),
        camera_width=1024, camera_height=768, num_points2D_without_point3D=5)
    pycolmap.set_random_seed(7)
    rec = pycolmap.synthesize_dataset(opts)
    pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(
        point2D_stddev=0.5, point3D_stddev=0.02, rig_from_world_rotation_stddev=0.2,
        rig_from_world_translation_stddev=0.02), rec)
    tmp.mkdir(parents=True, exist_ok=True)
    rec.write_text(str(tmp))
    return tmp


def _check_report(out: Path):
    rep = json.loads((out / "crosscheck.json").read_text())
    assert {"quantities", "all_pass", "jaxcal_time_s", "colmap_time_s"} <= set(rep)
    for q in rep["quantities"]:
        assert CONTRACT <= set(q)
    failed = [(q["name"], q["difference"], q["tolerance"]) for q in rep["quantities"] if not q["pass"]]
    assert not failed and rep["all_pass"]
    names = " ".join(q["name"] for q in rep["quantities"])
    for must in ("final cost", "RMS", "pose rotation", "points", "intrinsic covariance", "pose covariance"):
        assert must in names
    assert (out / "crosscheck.md").read_text().count("| yes |") == len(rep["quantities"])
    return rep


@pytest.mark.colmap
def test_cup_model_crosscheck_passes_all_tolerances(tmp_path):
    rep = crosscheck(CUP, tmp_path, progress=lambda m: None)
    _check_report(tmp_path)
    # the adjusted model, re-read by pycolmap and re-projected by pycolmap, has jaxcal's RMS
    from jaxcal.validate.colmap import reprojection_rms

    adj = read_colmap(tmp_path / "model")
    assert adj.num_points == rep["info"]["num_points"]
    rms = next(q for q in rep["quantities"] if q["name"].startswith("RMS"))
    rec = pycolmap.Reconstruction(str(tmp_path / "model"))
    np.testing.assert_allclose(reprojection_rms(rec)[0], rms["jaxcal"], rtol=1e-9)


@pytest.mark.colmap
@pytest.mark.parametrize("model,params", [
    ("SIMPLE_RADIAL", [900.0, 512.0, 384.0, 0.05]),
    pytest.param("OPENCV", [900.0, 910.0, 515.0, 380.0, 0.05, -0.02, 1e-3, -5e-4],
                 marks=pytest.mark.slow),  # CI time: SIMPLE_RADIAL covers the path fast
])
def test_noisy_synthetic_crosscheck_passes_all_tolerances(model, params, tmp_path):
    src = _noisy_synthetic(tmp_path / "src", model, params)
    crosscheck(src, tmp_path / "out", progress=lambda m: None)
    rep = _check_report(tmp_path / "out")
    assert rep["info"]["model"] == model
    assert (tmp_path / "out" / "model" / "cameras.txt").is_file()  # same format as the input


def test_s_transform_moves_covariance_to_the_other_minimal_gauge():
    # A 2-parameter network with a 1-D null space n: fixing x0 or x1 are two minimal gauges.
    rng = np.random.default_rng(0)
    n = np.array([1.0, 2.0, 0.5])
    J = rng.normal(size=(10, 3))
    J -= np.outer(J @ n, n) / (n @ n)  # J n = 0
    def cov_fixing(k):
        keep = [i for i in range(3) if i != k]
        C = np.zeros((3, 3))
        C[np.ix_(keep, keep)] = np.linalg.inv(J[:, keep].T @ J[:, keep])
        return C
    np.testing.assert_allclose(s_transform(cov_fixing(0), n, 1), cov_fixing(1), atol=1e-12)


def test_cli_refuses_a_non_empty_out_and_reports_bad_models_in_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "x").write_text("keep")
    assert main(["colmap-check", str(CUP), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["colmap-check", str(tmp_path / "missing"), "--out", str(tmp_path / "o2")]) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error" in ln]
    assert len(err) == 1 and "missing" in err[0] and "does not exist" in err[0]
    assert err[0].startswith("jaxcal colmap-check: error:")


@pytest.mark.colmap
@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_extras_model_change_and_gcps_write_a_new_colmap_model(tmp_path):
    from jaxcal.validate.colmap import extras

    opts = pycolmap.SyntheticDatasetOptions(
        num_rigs=1, num_cameras_per_rig=1, num_frames_per_rig=6, num_points3D=80,
        camera_model_id=pycolmap.CameraModelId.SIMPLE_RADIAL, camera_params=[900.0, 512.0, 384.0, 0.02],
        camera_width=1024, camera_height=768)
    pycolmap.set_random_seed(5)
    truth = pycolmap.synthesize_dataset(opts)
    rec = pycolmap.Reconstruction(truth)
    pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(point2D_stddev=0.3), rec)
    src = tmp_path / "src"
    src.mkdir()
    rec.write_binary(str(src))
    # GCPs: five true points moved to UTM-like coordinates; their observations from the images
    shift = np.array([500000.0, 4000000.0, 200.0])
    lines, names = [], []
    for k, pid in enumerate(sorted(truth.points3D)[:5]):
        name = f"P{k}"
        names.append(name)
        x, y, z = (float(c) for c in truth.points3D[pid].xyz + shift)
        lines.append(f"{name} {x!r} {y!r} {z!r} 0.001")
        for el in rec.points3D[pid].track.elements:
            im = rec.images[el.image_id]
            u, v = (float(c) for c in im.points2D[el.point2D_idx].xy)
            lines.append(f"{name} {im.name} {u!r} {v!r}")
    gcp = tmp_path / "gcp.txt"
    gcp.write_text("\n".join(lines) + "\n")
    rep = extras(src, tmp_path / "extras", gcp=str(gcp), check=["P4"], model_change="OPENCV",
                 progress=lambda m: None)
    out = pycolmap.Reconstruction(str(tmp_path / "extras" / "model"))
    assert {c.model.name for c in out.cameras.values()} == {"OPENCV"}
    assert out.num_points3D() == rec.num_points3D() + 4  # the 4 GCPs are new points
    assert rep["termination"] == "converged"
    chk = rep["check_points"]
    assert chk is not None
    # the check point is reconstructed in the georeferenced frame near its true position
    # (0.3 px noise at f = 900 px and ~5 units range: a few mm; a wrong datum gives >> 0.1)
    assert chk["names"] == ["P4"] and chk["rmse_3d"] < 0.05
