"""Real-block workflow (jaxcal adjust/compare with GCPs) on a pycolmap-synthesised block whose
truth is known: check points against their true coordinates, the pixel-convention detection
against pixels written at half scale, leave-one-out, compile sharing, contract keys, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from jaxcal.cli import main as cli  # noqa: E402

SHIFT = np.array([500000.0, 5800000.0, 100.0])  # UTM 33N-sized coordinates
CONTRACT = ("images_total", "images_registered", "num_points", "num_observations", "rms_px", "crs",
            "intrinsics", "intrinsics_sigma", "control", "check_rmse_m")
ROW = ("name", "role", "dx_m", "dy_m", "dz_m", "reproj_px", "n_images")


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    """(model_dir, truth reconstruction, noisy reconstruction, gcp point ids, tmp)."""
    tmp = tmp_path_factory.mktemp("block")
    opts = pycolmap.SyntheticDatasetOptions(
        num_rigs=1, num_cameras_per_rig=1, num_frames_per_rig=8, num_points3D=120,
        camera_model_id=pycolmap.CameraModelId.SIMPLE_RADIAL, camera_params=[900.0, 512.0, 384.0, 0.02],
        camera_width=1024, camera_height=768)
    pycolmap.set_random_seed(11)
    truth = pycolmap.synthesize_dataset(opts)
    rec = pycolmap.Reconstruction(truth)
    pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(point2D_stddev=0.3), rec)
    src = tmp / "model"
    src.mkdir()
    rec.write_binary(str(src))
    # six well-spread points observed in >= 3 images become the control points
    ids = [p for p in sorted(truth.points3D) if truth.points3D[p].track.length() >= 3]
    xyz = np.array([truth.points3D[p].xyz for p in ids])
    c = xyz[:, :2].mean(0)
    ang = np.arctan2(xyz[:, 1] - c[1], xyz[:, 0] - c[0])
    far = np.linalg.norm(xyz[:, :2] - c, axis=1)
    pick = []
    for a in np.linspace(-np.pi, np.pi, 6, endpoint=False):
        k = np.argmax(far * (np.cos(ang - a) > 0.8))
        if ids[k] not in pick:
            pick.append(ids[k])
    return src, truth, rec, pick, tmp


def _odm(block, path, *, scale=1.0, extra_rows=(), names=True):
    """An ODM gcp_list.txt (EPSG:32633) of the control points, pixels in OpenCV's origin measured
    on an image `1/scale` the size."""
    src, truth, rec, pick, _ = block
    rows = ["EPSG:32633"]
    for k, pid in enumerate(pick):
        x, y, z = (float(c) for c in truth.points3D[pid].xyz + SHIFT)
        for el in rec.points3D[pid].track.elements:
            im = rec.images[el.image_id]
            u, v = (float(c) for c in im.points2D[el.point2D_idx].xy / scale - 0.5)
            rows.append(f"{x!r} {y!r} {z!r} {u!r} {v!r} {im.name}" + (f" G{k}" if names else ""))
    rows += list(extra_rows)
    path.write_text("\n".join(rows) + "\n")
    return path


def _report(out):
    return json.loads((out / "report.json").read_text())


@pytest.mark.colmap
def test_adjust_with_gcps_and_a_check_point_hits_the_truth(block, tmp_path, capsys):
    src, truth, rec, pick, _ = block
    x, y, z = (float(c) for c in truth.points3D[pick[0]].xyz + SHIFT)
    gcp = _odm(block, tmp_path / "gcp_list.txt", extra_rows=[f"{x!r} {y!r} {z!r} 10 10 absent_image.png G0"])
    out = tmp_path / "out"
    assert cli(["adjust", str(src), "--gcp", str(gcp), "--check", "G5", "--out", str(out), "--quiet"]) == 0
    rep = _report(out)
    assert all(k in rep for k in CONTRACT)
    assert rep["crs"] == "EPSG:32633" and rep["images_registered"] == 8
    assert {r["name"]: r["role"] for r in rep["control"]}["G5"] == "check"
    assert all(all(k in r for k in ROW) for r in rep["control"])
    # the check point never entered the adjustment: triangulated from the adjusted cameras it
    # lies at its true (surveyed) coordinates to the noise level (0.3 px at f = 900 px)
    chk = next(r for r in rep["control"] if r["name"] == "G5")
    assert np.hypot(chk["dx_m"], chk["dy_m"]) < 0.02 and abs(chk["dz_m"]) < 0.03
    assert rep["check_rmse_m"]["z"] == pytest.approx(abs(chk["dz_m"]))
    # the absent image is reported and skipped, not an error
    assert any("absent_image.png" in w for w in rep["warnings"])
    # georeferenced: the adjusted model is in map coordinates; tie points near their truth
    adj = pycolmap.Reconstruction(str(out / "adjusted"))
    d = [np.linalg.norm(adj.points3D[p].xyz - (truth.points3D[p].xyz + SHIFT)) for p in list(truth.points3D)[:50]
         if p in adj.points3D]
    assert np.median(d) < 0.05
    for f in ("report.md", "report.html", "residual_field.png", "overlap.png", "control_residuals.png",
              "pose_precision.png", "exports/calibration.json", "exports/points.ply"):
        assert (out / f).is_file(), f
    assert "data:image/png;base64," in (out / "report.html").read_text()
    # every camera has its posterior sigmas, and the centres' true errors are of that size
    rows = {r["name"]: r for r in rep["per_image"]}
    assert all(min(r["sigma_position_m"]) > 0 and min(r["sigma_rotation_deg"]) > 0 for r in rows.values())
    true_c = {im.name: im.projection_center() + SHIFT for im in truth.images.values()}
    z = np.concatenate([(im.projection_center() - true_c[im.name]) / rows[im.name]["sigma_position_m"]
                        for im in adj.images.values()])
    assert 0.05 < np.sqrt(np.mean(z ** 2)) < 6, z
    assert "## Camera precision" in (out / "report.md").read_text()


@pytest.mark.colmap
def test_half_scale_pixels_are_detected_and_give_the_same_result(block, tmp_path):
    from jaxcal.block.control import diagnose_control
    from jaxcal.io.colmap import read_colmap
    from jaxcal.io.gcp import read_control_file

    src = block[0]
    p = read_colmap(src)
    full = read_control_file(_odm(block, tmp_path / "a.txt"))
    half = read_control_file(_odm(block, tmp_path / "b.txt", scale=2.0))
    _, d_full = diagnose_control(p, full)
    fixed, d_half = diagnose_control(p, half)
    assert d_full.pixel_convention == "as given"
    assert d_half.pixel_convention == "scaled x2"
    assert any("half-resolution" in w for w in d_half.warnings)
    np.testing.assert_allclose(fixed.obs_pixels, full.obs_pixels, atol=1e-9)


@pytest.mark.colmap
def test_leave_one_out_shares_one_compile_and_reports_every_gcp(block, tmp_path):
    from jaxcal import ba
    from jaxcal.workflows.block import adjust_block, load_block

    src = block[0]
    gcp = _odm(block, tmp_path / "gcp.txt")
    b = load_block(src, gcp=gcp)
    n0 = ba.num_compiled()
    outcome = adjust_block(b, check_loo=True)
    n_gcp = len(b.prep.names)
    assert n_gcp == 6
    assert len(outcome["loo_rows"]) == n_gcp
    assert ba.num_compiled() - n0 <= 2  # the main solve (with covariance) and the LOO solves
    z = [abs(r["dz_m"]) for r in outcome["loo_rows"]]
    assert max(z) < 0.05  # every left-out GCP lands on its truth (noise level)
    assert outcome["loo_rmse"]["z"] == pytest.approx(np.sqrt(np.mean(np.square(z))))


@pytest.mark.colmap
def test_compare_writes_the_contract_and_a_recommendation(block, tmp_path):
    from jaxcal.workflows.compare import compare_block

    gcp = _odm(block, tmp_path / "gcp.txt")
    out = compare_block(block[0], tmp_path / "cmp", gcp=gcp, progress=lambda m: None)
    j = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert {"strategies", "recommendation"} <= set(j)
    names = [s["name"] for s in j["strategies"]]
    assert names[0] == "self-calibration" and "transferred from half" in names
    for s in j["strategies"]:
        assert {"name", "check_rmse_m", "dome_amplitude_m", "intrinsics", "intrinsics_sigma",
                "corr_f_k1"} <= set(s)
        assert s["check_rmse_m"]["z"] < 0.05  # leave-one-out on a noise-only block
    assert j["recommendation"] and out["num_compiled"] >= 1
    assert (tmp_path / "cmp" / "compare.md").is_file()


@pytest.mark.colmap
def test_bad_control_input_is_one_line_and_leaves_no_output(block, tmp_path, capsys):
    src, truth, rec, pick, _ = block
    im = rec.images[next(iter(rec.images))].name
    gcp = _odm(block, tmp_path / "g.txt", extra_rows=[f"{float(SHIFT[0]) + 3!r} {float(SHIFT[1])!r} 99.0 5000 10 {im} G9",
                                                       f"{float(SHIFT[0]) + 3!r} {float(SHIFT[1])!r} 99.0 50 10 x.png G9"])
    out = tmp_path / "o"
    assert cli(["adjust", str(src), "--gcp", str(gcp), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "outside image" in err[0] and f"{gcp}:" in err[0]
    assert not out.exists()
    assert cli(["adjust", str(src), "--gcp", str(_odm(block, tmp_path / "ok.txt")), "--check", "NOPE",
                "--out", str(out)]) == 2
    assert "NOPE" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.colmap
def test_overwrite_replaces_the_folder_never_merges(block, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    gcp = _odm(block, tmp_path / "g.txt")
    assert cli(["adjust", str(block[0]), "--gcp", str(gcp), "--out", str(out), "--quiet"]) == 2
    assert (out / "stale.txt").is_file()  # refused, untouched
    assert cli(["adjust", str(block[0]), "--gcp", str(gcp), "--out", str(out), "--overwrite",
                "--quiet", "--point-covariance"]) == 0
    assert not (out / "stale.txt").exists() and (out / "report.json").is_file()
    sig = np.load(out / "point_sigmas.npy")  # tie points, then the control points
    rep = _report(out)
    assert sig.shape == (rep["num_points"] + len(rep["control"]), 3)
    assert np.nanmedian(sig) < 0.05 and np.isfinite(sig[:rep["num_points"]]).mean() > 0.9


@pytest.mark.colmap
def test_compare_bad_input_is_one_line(block, tmp_path, capsys):
    out = tmp_path / "c"
    cases = [
        ["compare", str(tmp_path / "nope"), "--gcp", str(_odm(block, tmp_path / "g.txt")), "--out", str(out)],
        ["compare", str(block[0]), "--gcp", str(tmp_path / "missing.txt"), "--out", str(out)],
        ["compare", str(block[0]), "--gcp", str(_odm(block, tmp_path / "g2.txt")), "--check", "NOPE",
         "--out", str(out)],
    ]
    for argv in cases:
        assert cli(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("jaxcal compare: error:"), err
        assert "Traceback" not in err[0]
        assert not out.exists()


@pytest.mark.colmap
def test_two_gcps_give_a_free_network_and_say_so(block, tmp_path):
    src, truth, rec, pick, _ = block
    full = _odm(block, tmp_path / "g.txt").read_text().splitlines()
    two = [full[0]] + [ln for ln in full[1:] if ln.endswith((" G0", " G1"))]
    gcp = tmp_path / "two.txt"
    gcp.write_text("\n".join(two) + "\n")
    out = tmp_path / "o"
    assert cli(["adjust", str(src), "--gcp", str(gcp), "--out", str(out), "--quiet"]) == 0
    rep = _report(out)
    assert rep["datum"].startswith("free network")
    assert any("no datum" in w for w in rep["warnings"])
    assert all(r["dz_m"] is None and r["role"] == "gcp" and r["no_datum"] for r in rep["control"])


@pytest.mark.colmap
def test_pre_calibration_fixed_is_held_and_a_wrong_size_is_refused(block, tmp_path, capsys):
    from jaxcal._fileio import atomic_write_json
    from jaxcal.io.calibration import calibration_dict_from_params

    src, truth, rec, pick, _ = block
    cam = truth.cameras[next(iter(truth.cameras))]
    good = tmp_path / "calib.json"
    atomic_write_json(good, calibration_dict_from_params("SIMPLE_RADIAL", 1024, 768, list(cam.params),
                                                         sigma=[1.0, 0.5, 0.5, 1e-3]))
    gcp = _odm(block, tmp_path / "g.txt")
    out = tmp_path / "fixed"
    assert cli(["adjust", str(src), "--gcp", str(gcp), "--calibration", str(good), "--calibration-mode",
                "fixed", "--out", str(out), "--quiet"]) == 0
    rep = _report(out)
    np.testing.assert_array_equal([rep["intrinsics"][n] for n in ("f", "cx", "cy", "k")], list(cam.params))
    bad = tmp_path / "bad.json"
    atomic_write_json(bad, calibration_dict_from_params("SIMPLE_RADIAL", 2048, 1536, list(cam.params)))
    capsys.readouterr()
    assert cli(["adjust", str(src), "--gcp", str(gcp), "--calibration", str(bad), "--calibration-mode",
                "prior", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2048x1536" in err[0]
    assert not (tmp_path / "b").exists()


STATUS = ("status", "w", "redundancy", "reason")


@pytest.mark.colmap
def test_a_mis_clicked_marker_is_rejected_and_the_report_says_so(block, tmp_path):
    """One marker 40 px off (a target clicked beside itself): data snooping rejects that
    observation, names it, and no control point keeps an image residual above 5x the
    estimated marker sigma without being reported rejected."""
    lines = _odm(block, tmp_path / "g.txt").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.endswith(" G2"))
    tok = lines[k].split()
    tok[3] = repr(float(tok[3]) + 40.0)
    lines[k] = " ".join(tok)
    gcp = tmp_path / "blunder.txt"
    gcp.write_text("\n".join(lines) + "\n")
    out = tmp_path / "o"
    assert cli(["adjust", str(block[0]), "--gcp", str(gcp), "--check", "G5", "--out", str(out),
                "--quiet"]) == 0
    rep = _report(out)
    assert all(all(key in r for key in ROW + STATUS) for r in rep["control"])
    rej = rep["snooping"]["rejections"]
    assert [(r["kind"], r["point"], r["image"]) for r in rej] == [("marker", "G2", tok[5])]
    g2 = next(r for r in rep["control"] if r["name"] == "G2")
    assert g2["status"] == "gcp" and g2["markers_rejected"] == [tok[5]]
    vc = {c["group"]: c for c in rep["variance_components"]}
    assert set(vc) >= {"tie", "marker", "gcp_xy", "gcp_z"}
    assert all(set(c) >= {"group", "sigma_prior", "sigma_estimated", "redundancy", "determined"}
               for c in rep["variance_components"])
    # the synthesised pixels have 0.3 px noise: the marker sigma comes out near it, not the 1 px
    # the rays' meeting (with the blunder) suggested
    assert 0.2 < vc["marker"]["sigma_estimated"] < 0.45
    ms = vc["marker"]["sigma_estimated"]
    for r in rep["control"]:
        for m in r["markers"]:
            assert m["residual_px"] <= 5 * ms or m["status"] == "rejected", (r["name"], m)
    assert rep["camera_model"]["used"] == "SIMPLE_RADIAL"
    assert [c["name"] for c in rep["camera_model"]["candidates"]] == ["SIMPLE_RADIAL"]
    md = (out / "report.md").read_text()
    assert md.splitlines()[2].startswith("**Datum:** 5 GCPs")
    assert "1 blunder rejected: marker of G2" in md
    chk = next(r for r in rep["control"] if r["name"] == "G5")
    assert np.hypot(chk["dx_m"], chk["dy_m"]) < 0.02 and abs(chk["dz_m"]) < 0.03


@pytest.mark.colmap
def test_all_zero_heights_are_2d_control_with_a_named_plane_datum(block, tmp_path):
    lines = _odm(block, tmp_path / "g.txt").read_text().splitlines()
    flat = [lines[0]] + [" ".join(ln.split()[:2] + ["0"] + ln.split()[3:]) for ln in lines[1:]]
    gcp = tmp_path / "flat.txt"
    gcp.write_text("\n".join(flat) + "\n")
    out = tmp_path / "o"
    assert cli(["adjust", str(block[0]), "--gcp", str(gcp), "--check", "G5", "--out", str(out),
                "--quiet"]) == 0
    rep = _report(out)
    assert "best-fitting plane" in rep["datum"] and "2-D GCPs" in rep["datum"]
    assert any("taken as 2-D control" in w for w in rep["warnings"])
    assert {r["status"] for r in rep["control"]} == {"2d", "check"}
    assert all(r["dz_m"] is None for r in rep["control"])
    assert rep["check_rmse_m"]["z"] is None and rep["check_rmse_m"]["x"] is not None
    assert "gcp_z" not in {c["group"] for c in rep["variance_components"]}
    # the horizontal check still hits its truth: the plane datum does not bend the block
    chk = next(r for r in rep["control"] if r["name"] == "G5")
    assert np.hypot(chk["dx_m"], chk["dy_m"]) < 0.05
