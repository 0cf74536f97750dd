"""GCP files (jaxcal text format, OpenDroneMap gcp_list.txt) and attaching them to a problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jaxcal.camera import img_from_cam
from jaxcal.geometry import so3
from jaxcal.io import FormatError
from jaxcal.geometry.similarity import umeyama
from jaxcal.io.gcp import attach_control, read_gcp_file, read_odm_gcp_list

ODM = Path("/work/shared/data/odm_gcp_examples")
needs_odm = pytest.mark.skipif(not ODM.is_dir(), reason="shared ODM examples not mounted")


def test_text_format_reads_points_sigmas_kinds_and_observations(tmp_path):
    f = tmp_path / "gcp.txt"
    f.write_text("CRS EPSG:32617\n# comment\nG1 441024.1 4564001.8 345.1 0.02 0.03\n"
                 "C1 440934.5 4564245.8 350.6 0.05 check\nG1 IMG_1.jpg 100.5 200.25  # obs\n"
                 "C1 IMG_2.jpg 10 20\n")
    cp = read_gcp_file(f)
    assert cp.names == ("G1", "C1") and cp.crs == "EPSG:32617"
    np.testing.assert_array_equal(cp.sigma, [[0.02, 0.02, 0.03], [0.05, 0.05, 0.05]])
    np.testing.assert_array_equal(cp.is_check, [False, True])
    np.testing.assert_array_equal(cp.obs_point, [0, 1])
    np.testing.assert_array_equal(cp.obs_pixels, [[100.5, 200.25], [10, 20]])
    cp2 = read_gcp_file(f, pixel_origin="opencv")
    np.testing.assert_array_equal(cp2.obs_pixels - cp.obs_pixels, 0.5)


@pytest.mark.parametrize("text,match", [
    ("G1 1 2 x 0.1\n", r"gcp.txt:1: expected a number for Z \(got 'x'\)"),
    ("G1 1 2 3\n", r"gcp.txt:1: observation of point 'G1', which no point line defines"),
    ("G1 1 2 3 0.1\nG1 1 2 3 0.1\n", r"gcp.txt:2: point 'G1' is defined twice"),
    ("G1 1 2 3 0 \n", r"gcp.txt:1: point 'G1': sigma must be > 0"),
    ("G1 1 2 3 0.1 4 5 6\n", r"gcp.txt:1: expected 'name X Y Z sigma"),
])
def test_text_format_errors_name_line_and_token(tmp_path, text, match):
    f = tmp_path / "gcp.txt"
    f.write_text(text)
    with pytest.raises(FormatError, match=match):
        read_gcp_file(f)


@needs_odm
def test_odm_utm_file_groups_rows_by_gcp_name():
    cp = read_odm_gcp_list(ODM / "odm_tests" / "gcp_extras.txt")
    rows = [s.split() for s in (ODM / "odm_tests" / "gcp_extras.txt").read_text().splitlines()[1:] if s.strip()]
    assert cp.crs == "WGS84 UTM 16N"
    assert len(cp.obs_point) == len(rows)
    assert set(cp.names) == {r[6] for r in rows}
    np.testing.assert_array_equal(cp.obs_pixels[0], [float(rows[0][3]) + 0.5, float(rows[0][4]) + 0.5])
    np.testing.assert_array_equal(cp.xyz[cp.obs_point[0]], [float(v) for v in rows[0][:3]])


@needs_odm
def test_odm_rows_without_names_group_by_coordinates():
    cp = read_odm_gcp_list(ODM / "odm_data_bellus" / "gcp_list.txt", sigma_m=0.02)
    assert len(cp.names) == 4 and len(cp.obs_point) == 4
    np.testing.assert_array_equal(cp.sigma, 0.02)


@needs_odm
def test_odm_geographic_crs_becomes_local_enu_metres():
    cp = read_odm_gcp_list(ODM / "odm_tests" / "gcp_latlon_valid.txt")
    lon = [-85.61322729531112, -85.612848642726888]
    lat = [44.701151842605441, 44.701023803183617]
    # independent small-distance check: east ~ dlon * R cos(lat), north ~ dlat * R (WGS84 radii)
    east = np.radians(lon[1] - lon[0]) * 6388838.0 * np.cos(np.radians(lat[0]))
    north = np.radians(lat[1] - lat[0]) * 6367449.0
    i = cp.obs_point[1]
    np.testing.assert_allclose(cp.xyz[i, :2], [east, north], rtol=2e-3)
    np.testing.assert_allclose(cp.xyz[i, 2], 1.0, atol=0.01)


def test_odm_missing_crs_line_is_reported(tmp_path):
    f = tmp_path / "gcp_list.txt"
    f.write_text("1 2 3 4 5 a.jpg\n")
    with pytest.raises(FormatError, match="gcp_list.txt:1: first line must be the coordinate system"):
        read_odm_gcp_list(f)


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(6, 3))
    R = np.asarray(so3.exp(np.array([0.3, -0.2, 0.9])))
    dst = 2.5 * src @ R.T + [1e5, 2e5, 30]
    s, R2, t = umeyama(src, dst)
    np.testing.assert_allclose([s], [2.5], rtol=1e-12)
    np.testing.assert_allclose(R2, R, atol=1e-12)


def _toy_problem(rng):
    from jaxcal.ba import BundleProblem

    n_img = 4
    centres = np.array([[-2.0, -1, -10], [2, -1, -10], [2, 1, -10], [-2, 1, -10]])
    quat = np.tile([1.0, 0, 0, 0], (n_img, 1))
    trans = -centres
    pts = rng.uniform(-3, 3, (30, 3)) * [1, 1, 0.3]
    R = np.eye(3)
    uv, ks, ps = [], [], []
    K = np.array([800.0, 320, 240])
    for i in range(n_img):
        pc = pts @ R.T + trans[i]
        u, _ = img_from_cam("SIMPLE_PINHOLE", K, pc)
        uv.append(np.asarray(u))
        ks.append(np.full(len(pts), i))
        ps.append(np.arange(len(pts)))
    return BundleProblem("SIMPLE_PINHOLE", K[None], np.zeros(n_img, np.int64), quat, trans, pts,
                         np.concatenate(uv), np.concatenate(ks), np.concatenate(ps),
                         image_names=tuple(f"img{i}.jpg" for i in range(n_img)),
                         camera_sizes=np.array([[640, 480]]))


def test_attach_control_georeferences_triangulates_and_makes_coordinates_local(tmp_path):
    rng = np.random.default_rng(1)
    p = _toy_problem(rng)
    # survey frame = model frame scaled by 3, rotated, shifted to UTM-like magnitudes
    R = np.asarray(so3.exp(np.array([0.0, 0.0, 0.7])))
    s, t = 3.0, np.array([441000.0, 4564000.0, 300.0])
    gcp_model = np.array([[-2.0, -2, 0.5], [2, -2, -0.3], [2, 2, 0.2], [-2, 2, 0.0], [0, 0, 0.4]])
    gcp_world = s * gcp_model @ R.T + t
    lines = [f"G{g} {x} {y} {z} 0.02" for g, (x, y, z) in enumerate(gcp_world[:4])]
    lines.append(f"C4 {gcp_world[4][0]} {gcp_world[4][1]} {gcp_world[4][2]} 0.02 check")
    for g in range(5):
        for i in range(4):
            uv, _ = img_from_cam("SIMPLE_PINHOLE", p.intrinsics[0], gcp_model[g] + p.translation[i])
            lines.append(f"{'C' if g == 4 else 'G'}{g} img{i}.jpg {uv[0]} {uv[1]}")
    f = tmp_path / "gcp.txt"
    f.write_text("\n".join(lines) + "\n")
    q = attach_control(p, read_gcp_file(f))
    assert q.gcp_names == ("G0", "G1", "G2", "G3") and q.check_names == ("C4",)
    np.testing.assert_allclose(q.origin, np.round(gcp_world[:4].mean(0)))
    # the triangulated GCPs, after georeferencing, sit on their surveyed local coordinates
    np.testing.assert_allclose(q.points[q.gcp_point], q.gcp_xyz, atol=1e-6)
    # tie points moved with the same similarity
    np.testing.assert_allclose(q.points[:30] + q.origin, s * p.points @ R.T + t, atol=1e-6)
    # reprojections of the moved problem still match the observations (poses moved consistently)
    Rq = np.asarray(so3.matrix_from_quat(q.quat_wxyz))[q.obs_image]
    pc = np.einsum("kij,kj->ki", Rq, q.points[q.obs_point]) + q.translation[q.obs_image]
    uv, _ = img_from_cam(q.model, q.intrinsics[0], pc)
    np.testing.assert_allclose(np.asarray(uv), q.obs_pixels, atol=1e-6)
    assert len(q.check_obs_image) == 4 and np.all(q.check_obs_point == 0)
    q.validate()


@needs_odm
def test_read_control_file_tells_the_two_formats_apart(tmp_path):
    from jaxcal.io.gcp import read_control_file

    f = tmp_path / "mine.txt"
    f.write_text("# points\nG1 1 2 3 0.1\nG1 a.jpg 1 2\n")
    assert read_control_file(f).crs is None
    cp = read_control_file(ODM / "odm_tests" / "gcp_utm_north_valid.txt")
    assert cp.crs == "WGS84 UTM 16N"
    cp = read_control_file(ODM / "odm_tests" / "gcp_latlon_valid.txt")
    assert cp.enu_origin_llh is not None


def test_position_priors_from_gnss_georeference_the_problem_in_local_enu():
    from jaxcal.io.gcp import attach_position_priors

    p = _toy_problem(np.random.default_rng(3))
    # GNSS: the model's centres scaled by 4 and rotated 30 deg about up, as small lat/lon offsets
    ang = np.radians(30.0)
    Rz = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    C = -p.translation  # identity rotations
    enu = 4.0 * (C - C[0]) @ Rz.T
    lat0, lon0 = 46.84, -91.99
    lat = lat0 + np.degrees(enu[:, 1] / 6367449.0)
    lon = lon0 + np.degrees(enu[:, 0] / (6388838.0 * np.cos(np.radians(lat0))))
    q = attach_position_priors(p, lat, lon, 198.0 + enu[:, 2], sigma_xy_m=2.0, sigma_z_m=4.0)
    np.testing.assert_allclose(q.position_prior_xyz, enu, atol=0.05)  # small-offset approximation
    Rq = np.asarray(so3.matrix_from_quat(q.quat_wxyz))
    Cq = -np.einsum("kji,kj->ki", Rq, q.translation)
    # moved onto the priors, up to the mm-level inconsistency of the small-offset lat/lon above
    np.testing.assert_allclose(Cq, q.position_prior_xyz, atol=5e-3)
    np.testing.assert_array_equal(q.position_prior_sigma[0], [2.0, 2.0, 4.0])
    assert q.meta["control"]["enu_origin_llh"][0] == pytest.approx(lat0)
    q.validate()
