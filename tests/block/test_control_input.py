"""Messy control input against a simulated block whose truth is known (jaxcal.sim): 2-D control
(per-point ``2d`` roles, all-equal heights), heights in feet in a metre CRS, a single GCP, every
observation in one image, and 2-D points named as check points. The control goes through a
jaxcal text file in EPSG:32633 and the local frame, as `jaxcal adjust` reads it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jaxcal.block.control import (FEET_PER_M, check_roles, detect_2d_control, diagnose_control,
                                  similarity_fit)
from jaxcal.geometry import so3_np
from jaxcal.geometry.similarity import umeyama
from jaxcal.io.crs import LocalFrame
from jaxcal.io.gcp import read_control_file, transform_problem

SHIFT = np.array([500000.0, 5800000.0, 100.0])  # UTM 33N-sized coordinates


@pytest.fixture(scope="module")
def sim():
    """(problem, control): 6 GCPs and 2 check points on undulating terrain (GCP height
    spread about 3 m about their plane); the block at its true poses, then moved by a similarity
    so that its frame is not the survey's."""
    from jaxcal.sim.control_block import make_control_block

    cb = make_control_block(seed=0, num_gcp=6, num_check=2)
    p = cb.problem.replace(quat_wxyz=cb.truth["quat_wxyz"], translation=cb.truth["translation"],
                           intrinsics=cb.truth["intrinsics"][None])
    R = so3_np.matrix_from_quat(so3_np.quat_from_axis_angle(np.array([[0.3, -0.5, 1.2]])))[0]
    return transform_problem(p, 0.37, R, np.array([3.0, -7.0, 11.0])), cb.control


def _write(sim, path, *, height_factor=1.0, zero_heights=False, roles=None, points=None, images=None):
    """A jaxcal text file of the control (EPSG:32633): heights times `height_factor`, written as 0
    where `zero_heights` (True: all; or names), roles {name: word}, only `points` (names) and
    observations in `images` (names)."""
    _, c = sim
    rows = ["CRS EPSG:32633"]
    for k, n in enumerate(c.names):
        if points is not None and n not in points:
            continue
        x, y, z = (float(v) for v in c.xyz[k] + SHIFT)
        z = 0.0 if zero_heights is True or n in (zero_heights or ()) else z * height_factor
        role = (roles or {}).get(n, "check" if c.is_check[k] else "gcp")
        rows.append(f"{n} {x!r} {y!r} {z!r} 0.05 0.1 {role}")
    for k in range(len(c.obs_point)):
        n, im = c.names[c.obs_point[k]], c.obs_image_name[k]
        if (points is None or n in points) and (images is None or im in images):
            rows.append(f"{n} {im} {float(c.obs_pixels[k, 0])!r} {float(c.obs_pixels[k, 1])!r}")
    path.write_text("\n".join(rows) + "\n")
    return path


def _read_local(path):
    """The control file in its local frame, as jaxcal.block.workflow.load_block has it."""
    cp = read_control_file(path)
    frame = LocalFrame.for_points(cp.crs_obj, cp.xyz)
    return dataclasses.replace(cp, xyz=frame.to_local(cp.xyz)), frame


def _residuals(diag):
    return {r["name"]: r["helmert_residual_m"] for r in diag.per_point}


def test_similarity_fit_on_xy_only_recovers_the_similarity():
    rng = np.random.default_rng(3)
    src = rng.uniform(-50, 50, (8, 3)) * [1, 1, 0.1]
    R = so3_np.matrix_from_quat(so3_np.quat_from_axis_angle(np.array([[0.2, -0.1, 0.8]])))[0]
    dst = 2.5 * src @ R.T + [4e5, 5e6, 300]
    flat = np.array([True, False, True, False, True, False, True, True])
    wrong = dst.copy()
    wrong[flat, 2] = 0.0  # placeholder heights must not matter
    s, R2, t = similarity_fit(src, wrong, flat)
    # linear convergence, stopped at 1e-9 of the extent
    np.testing.assert_allclose(s, 2.5, rtol=1e-7)
    np.testing.assert_allclose(R2, R, atol=1e-7)
    s, R2, t = similarity_fit(src, dst, np.ones(8, bool))  # X Y alone, from a block with relief
    np.testing.assert_allclose(s * src @ R2.T + t, dst, atol=1e-6)


def test_metre_heights_give_no_warning_and_small_residuals(sim, tmp_path):
    cp, _ = _read_local(_write(sim, tmp_path / "m.txt"))
    _, d = diagnose_control(sim[0], cp)
    assert d.warnings == []
    assert len(d.usable) == 8 and max(_residuals(d).values()) < 0.5  # survey sigma 0.05 / 0.1 m


@pytest.mark.parametrize("factor", [FEET_PER_M, 3937 / 1200])  # international, US survey foot
def test_feet_heights_in_a_metre_crs_are_named(sim, tmp_path, factor):
    cp, _ = _read_local(_write(sim, tmp_path / "ft.txt", height_factor=factor))
    _, d = diagnose_control(sim[0], cp)
    feet = [w for w in d.warnings if "feet" in w]
    assert len(feet) == 1
    assert feet[0].startswith("control heights look like feet in a metre CRS (height spread 3.")
    assert "6 GCPs: GCP01, GCP02, GCP03, GCP04, GCP05, GCP06" in feet[0] and "convert them to metres" in feet[0]


def test_feet_are_not_suspected_without_a_metre_crs(sim, tmp_path):
    cp, _ = _read_local(_write(sim, tmp_path / "ft.txt", height_factor=FEET_PER_M))
    _, d = diagnose_control(sim[0], dataclasses.replace(cp, crs=None))
    assert not any("feet" in w for w in d.warnings)


def test_2d_roles_are_fitted_in_xy_only(sim, tmp_path):
    # heights written as 0, as 2-D files do: about 100 m below the terrain
    two_d = {"GCP01": "2d", "GCP03": "2d"}
    cp, _ = _read_local(_write(sim, tmp_path / "2d.txt", zero_heights=two_d, roles=two_d))
    np.testing.assert_array_equal(cp.is_2d, [True, False, True, False, False, False, False, False])
    _, d = diagnose_control(sim[0], cp)
    res = _residuals(d)
    assert d.warnings == [] and len(d.usable) == 8
    assert [r["is_2d"] for r in d.per_point][:3] == [True, False, True]
    # the surveyed coordinates are the truth plus 5 cm (X Y) / 10 cm (Z) noise: residuals of
    # that size; a fit that used the zero heights would leave metres
    assert res["GCP01"] < 0.3 and res["GCP03"] < 0.3 and max(res.values()) < 0.5
    _, plain = diagnose_control(sim[0], dataclasses.replace(cp, is_2d=None))
    assert max(_residuals(plain).values()) > 2.0


def test_all_zero_heights_are_taken_as_2d_control(sim, tmp_path):
    p, _ = sim
    cp, _ = _read_local(_write(sim, tmp_path / "z0.txt", zero_heights=True))
    flat, warn = detect_2d_control(cp)
    z0 = float(cp.xyz[0, 2])
    assert warn == [f"control heights are all {z0:.3f} m (8 points): taken as 2-D control (heights not "
                    f"surveyed); their vertical sigma is infinite and no Z check figure is computed"]
    assert flat.is_2d.all() and np.all(np.isinf(flat.sigma[:, 2])) and np.all(flat.sigma[:, :2] == 0.05)
    assert detect_2d_control(flat)[1] == []  # already 2-D: nothing more to say
    _, d = diagnose_control(p, flat)
    assert d.warnings == [] and max(_residuals(d).values()) < 0.5
    # the same file fitted with its zero heights is metres off: the X Y-only fit is what helps
    _, plain = diagnose_control(p, cp)
    assert max(_residuals(plain).values()) > 2.0


def test_detect_2d_control_leaves_surveyed_heights_and_replaces_the_odm_warning(sim, tmp_path):
    cp, _ = _read_local(_write(sim, tmp_path / "m.txt"))
    same, warn = detect_2d_control(cp)
    assert same is cp and warn == []
    f = tmp_path / "gcp_list.txt"
    f.write_text("WGS84 UTM 33N\n391000 5817000 0 1 2 a.jpg\n391050 5817000 0 1 2 b.jpg\n"
                 "391050 5817050 0 1 2 a.jpg\n")
    odm = read_control_file(f)
    assert len(odm.warnings) == 1 and "exactly 0" in odm.warnings[0]
    flat, warn = detect_2d_control(odm)
    assert flat.is_2d.all() and flat.warnings == () and warn[0].startswith("control heights are all 0.000 m (3 points)")


def test_check_roles_allows_a_2d_check_point_with_a_warning(sim, tmp_path):
    cp, _ = _read_local(_write(sim, tmp_path / "2d.txt", roles={"GCP02": "2d"}))
    assert check_roles(cp, ["GCP01"]) == []
    w = check_roles(cp, ["GCP02", "GCP01", "GCP02"])
    assert w == [f"--check GCP02: GCP02 is 2-D control (no surveyed height) in {cp.source}: it can be a "
                 f"check point only in X and Y; its Z is not checked"]
    with pytest.raises(ValueError, match=r"--check GCP9: no such point in .*2d.txt \(points: GCP01, GCP02"):
        check_roles(cp, ["GCP9"])


def test_one_gcp_says_there_is_no_datum(sim, tmp_path):
    cp, _ = _read_local(_write(sim, tmp_path / "one.txt", points={"GCP02", "CHK01"}))
    _, d = diagnose_control(sim[0], cp)
    assert d.usable == ["GCP02", "CHK01"]
    assert d.warnings == ["the control file has one GCP only (GCP02): a datum needs >= 3 GCPs (3-D) or "
                          "camera positions; without camera positions the block is adjusted as a free "
                          "network and GCP02 is only a tie point"]


def test_every_observation_in_one_image_is_one_line(sim, tmp_path):
    _, c = sim
    image = c.obs_image_name[int(np.flatnonzero(c.obs_point == 0)[0])]
    cp, _ = _read_local(_write(sim, tmp_path / "img.txt", images={image}))
    _, d = diagnose_control(sim[0], cp)
    assert d.usable == []
    k = int(np.sum(np.isin(np.array(c.obs_image_name), [image])))
    assert d.warnings == [f"all {k} control observations are in one image ({image}): the points cannot be "
                          f"triangulated (each needs >= 2 images), so none is usable; measure them in "
                          f"at least one more image"]


def test_umeyama_with_feet_heights_is_biased_and_the_xy_fit_is_not(sim, tmp_path):
    """Why the feet test takes its scale from X Y: the reference scale is the block's similarity
    (1 / 0.37), which the 3-D fit misses and the X Y-only fit recovers."""
    from jaxcal.block.control import match_images, triangulate_control

    p = sim[0]
    cp, _ = _read_local(_write(sim, tmp_path / "ft.txt", height_factor=FEET_PER_M, points=[
        f"GCP0{k}" for k in range(1, 7)]))
    img = match_images(p.image_names, cp.obs_image_name)
    X, _, _ = triangulate_control(p, img, cp.obs_pixels, cp.obs_point, len(cp.names))
    s3 = umeyama(X, cp.xyz)[0]
    s2 = similarity_fit(X, cp.xyz, np.ones(len(X), bool))[0]
    assert abs(s2 * 0.37 - 1) < 0.005 < abs(s3 * 0.37 - 1)
