"""GCP files (jaxcal text format, OpenDroneMap gcp_list.txt, OpenSfM JSON, Metashape XML) and
attaching them to a problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jaxcal.camera import img_from_cam
from jaxcal.geometry import so3
from jaxcal.io import FormatError
from jaxcal.geometry.similarity import umeyama
from jaxcal.io.crs import LocalFrame
from jaxcal.io.gcp import (ControlPoints, attach_control, check_pixels, read_control_file, read_gcp_file,
                           read_metashape_markers, read_odm_gcp_list, read_opensfm_gcp)

DATA = Path(__file__).resolve().parents[1] / "data" / "gcp"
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
    ("G1 1 2 3 0.1\nG2 1 2 3 0.1 chek\n", r"gcp.txt:2: point 'G2': unknown role 'chek'; the word "
                                          r"after the sigmas must be one of gcp, check, 2d \(or nothing: gcp\) \(got 'chek'\)"),
    ("G1 1 2 3 0.1 0.2 3D\n", r"gcp.txt:1: point 'G1': unknown role '3D'"),
])
def test_text_format_errors_name_line_and_token(tmp_path, text, match):
    f = tmp_path / "gcp.txt"
    f.write_text(text)
    with pytest.raises(FormatError, match=match):
        read_gcp_file(f)


def test_text_format_2d_role_is_horizontal_control_with_infinite_vertical_sigma(tmp_path):
    f = tmp_path / "gcp.txt"
    f.write_text("G1 10 20 30 0.02 0.03\nH1 11 21 0 0.02 2d\nH2 12 22 0 0.02 0.04 2D\nC1 13 23 33 0.05 check\n"
                 "G1 a.jpg 1 2\nH1 a.jpg 3 4\n")
    cp = read_gcp_file(f)
    assert cp.sigma_given
    np.testing.assert_array_equal(cp.is_2d, [False, True, True, False])
    np.testing.assert_array_equal(cp.is_check, [False, False, False, True])
    np.testing.assert_array_equal(cp.sigma, [[0.02, 0.02, 0.03], [0.02, 0.02, np.inf],
                                             [0.02, 0.02, np.inf], [0.05, 0.05, 0.05]])
    # the flag follows subsets, and replacing the sigmas keeps a 2-D point's height unweighted
    s = cp.subset(["H2", "G1"]).with_sigma(0.01, 0.02)
    np.testing.assert_array_equal(s.is_2d, [False, True])
    np.testing.assert_array_equal(s.sigma, [[0.01, 0.01, 0.02], [0.01, 0.01, np.inf]])


def test_control_points_defaults_keep_old_constructor_calls_and_check_is_2d():
    args = (("A", "B"), np.zeros((2, 3)), np.full((2, 3), 0.1), np.zeros(2, bool), np.zeros(0, np.int64),
            (), np.zeros((0, 2)))
    cp = ControlPoints(*args)
    assert cp.sigma_given and cp.is_2d.dtype == bool
    np.testing.assert_array_equal(cp.is_2d, [False, False])
    with pytest.raises(ValueError, match=r"ControlPoints\(is_2d=...\) must have one entry per point \(2\)"):
        ControlPoints(*args, is_2d=[True])


def test_attach_control_georeferences_on_the_3d_gcps_and_ignores_a_2d_height():
    rng = np.random.default_rng(1)
    p = _toy_problem(rng)
    R = np.asarray(so3.exp(np.array([0.0, 0.0, 0.7])))
    s, t = 3.0, np.array([441000.0, 4564000.0, 300.0])
    gcp_model = np.array([[-2.0, -2, 0.5], [2, -2, -0.3], [2, 2, 0.2], [-2, 2, 0.0], [0, 0, 0.4]])
    gcp_world = s * gcp_model @ R.T + t
    surveyed = gcp_world.copy()
    surveyed[4, 2] = 0.0  # G4 is 2-D: its height is a placeholder
    cp = ControlPoints(tuple(f"G{g}" for g in range(5)), surveyed, np.full((5, 3), 0.02),
                       np.zeros(5, bool), *_all_views(p, gcp_model), is_2d=[False] * 4 + [True])
    q = attach_control(p, cp)
    # the similarity is the 3-D GCPs' one (exact data): a fit that used G4's height would tilt it
    np.testing.assert_allclose(q.points[:30] + q.origin, s * p.points @ R.T + t, atol=1e-6)
    np.testing.assert_array_equal(q.gcp_sigma[4], [0.02, 0.02, np.inf])
    np.testing.assert_array_equal(q.gcp_sigma[:4], 0.02)


def _all_views(p, model_xyz):
    """(obs_point, obs_image_name, obs_pixels) of points `model_xyz` in every _toy_problem image."""
    obs_pt, obs_img, obs_px = [], [], []
    for g in range(len(model_xyz)):
        for i in range(p.num_images):
            uv, _ = img_from_cam("SIMPLE_PINHOLE", p.intrinsics[0], model_xyz[g] + p.translation[i])
            obs_pt.append(g)
            obs_img.append(f"img{i}.jpg")
            obs_px.append(np.asarray(uv))
    return np.array(obs_pt), tuple(obs_img), np.array(obs_px)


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
def test_odm_geographic_crs_stays_lon_lat_and_gets_a_utm_frame():
    cp = read_odm_gcp_list(ODM / "odm_tests" / "gcp_latlon_valid.txt")
    lon = [-85.61322729531112, -85.612848642726888]
    lat = [44.701151842605441, 44.701023803183617]
    np.testing.assert_array_equal(cp.xyz, [[lon[0], lat[0], 150.5], [lon[1], lat[1], 151.5]])
    assert cp.crs_obj.is_geographic
    f = cp.local_frame()
    assert f.work_crs.to_epsg() == 32616  # zone 16: 90-84 W
    # independent small-distance check: east ~ dlon * R cos(lat), north ~ dlat * R (WGS84 radii);
    # UTM grid distances are scaled by k and the grid is rotated (meridian convergence)
    d = np.diff(f.to_local(cp.xyz), axis=0)[0]
    east = np.radians(lon[1] - lon[0]) * 6388838.0 * np.cos(np.radians(lat[0]))
    north = np.radians(lat[1] - lat[0]) * 6367449.0
    k = f.scale_factor(lat[0], lon[0])[0]
    np.testing.assert_allclose(np.hypot(d[0], d[1]), k * np.hypot(east, north), rtol=2e-3)
    np.testing.assert_allclose(d[2], 1.0, atol=1e-9)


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
def test_read_control_file_tells_the_formats_apart(tmp_path):
    f = tmp_path / "mine.txt"
    f.write_text("# points\nG1 1 2 3 0.1\nG1 a.jpg 1 2\n")
    assert read_control_file(f).crs is None
    cp = read_control_file(ODM / "odm_tests" / "gcp_utm_north_valid.txt")
    assert cp.crs == "WGS84 UTM 16N"
    cp = read_control_file(ODM / "odm_tests" / "gcp_latlon_valid.txt")
    assert cp.crs_obj.is_geographic
    assert read_control_file(DATA / "berlin_ground_control_points.json").names == ("0", "3")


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


def test_text_format_records_lines_source_and_validates_the_crs(tmp_path):
    f = tmp_path / "gcp.txt"
    f.write_text("CRS EPSG:32617\nG1 441024.1 4564001.8 345.1 0.02\n\nG1 a.jpg 1 2\nG1 b.jpg 3 4\n")
    cp = read_gcp_file(f)
    np.testing.assert_array_equal(cp.obs_line, [4, 5])
    assert cp.source == str(f) and cp.crs_obj.to_epsg() == 32617 and cp.warnings == ()
    f.write_text("CRS EPSG:99999\nG1 1 2 3 0.1\n")
    with pytest.raises(FormatError, match=r"gcp.txt:1: unknown coordinate system: crs not found"):
        read_gcp_file(f)


def test_boruszyn_is_six_gcps_with_a_height_warning():
    # the real file: 18 rows, 6 surveyed points; point 3 appears with heights 70 (line 8) and
    # 70.5 (lines 9, 10): one point, median height 70.5 m
    cp = read_odm_gcp_list(DATA / "boruszyn_gcp_list.txt")
    assert cp.crs == "EPSG:2180" and cp.crs_obj.to_epsg() == 2180
    assert len(cp.names) == 6 and len(cp.obs_point) == 18
    np.testing.assert_array_equal(cp.obs_line, np.arange(2, 20))
    np.testing.assert_array_equal(np.bincount(cp.obs_point), [3] * 6)
    assert cp.warnings == ("gcp3 (340594.082, 548098.123): heights 70.0 (line 8), 70.5 (lines 9, 10); "
                           "using the median 70.5 m",)
    np.testing.assert_array_equal(cp.xyz[2], [340594.082, 548098.123, 70.5])
    np.testing.assert_array_equal(cp.xyz[4], [340724.33, 548182.241, 68.35])
    np.testing.assert_array_equal(cp.obs_pixels[0], [149.5, 1620.5])  # opencv origin + 0.5
    assert cp.obs_image_name[0] == "img_4881.jpg"
    f = cp.local_frame()
    assert f.work_crs.to_epsg() == 2180 and np.all(np.abs(f.to_local(cp.xyz)) < 200)
    # subset and with_sigma keep the lines
    s = cp.subset(["gcp3", "gcp1"]).with_sigma(0.02, 0.05)
    assert s.names == ("gcp1", "gcp3")
    np.testing.assert_array_equal(s.obs_line, [2, 3, 4, 8, 9, 10])
    np.testing.assert_array_equal(s.obs_point, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(s.sigma, [[0.02, 0.02, 0.05]] * 2)
    with pytest.raises(ValueError, match=r"unknown points \['nope'\]"):
        cp.subset(["nope"])


def test_odm_unknown_crs_is_reported_at_line_1(tmp_path):
    f = tmp_path / "gcp_list.txt"
    f.write_text("EPSG:99999\n1 2 3 4 5 a.jpg\n")
    with pytest.raises(FormatError, match=r"gcp_list.txt:1: unknown coordinate system: crs not found: "
                                          r"EPSG:99999.*\(got 'EPSG:99999'\)"):
        read_odm_gcp_list(f)
    f.write_text("WGS84 UTM 99N\n1 2 3 4 5 a.jpg\n")
    with pytest.raises(FormatError, match=r"gcp_list.txt:1: unknown coordinate system"):
        read_odm_gcp_list(f)


def test_odm_height_conflict_of_1_m_or_more_is_an_error_naming_both_lines(tmp_path):
    f = tmp_path / "gcp_list.txt"
    f.write_text("EPSG:2180\n340594.082 548098.123 70 1 2 a.jpg\n340594.0825 548098.123 71.2 3 4 b.jpg\n")
    with pytest.raises(FormatError, match=r"gcp_list.txt:3: gcp1 \(340594.082, 548098.123\): heights 70.0 "
                                          r"\(line 2\) and 71.2 \(line 3\) differ by 1.2 m \(>= 1.0\)"):
        read_odm_gcp_list(f)
    # named points: X differs by 4 mm -> median and a warning; 2 m -> error
    f.write_text("EPSG:2180\n100.000 200 5 1 2 a.jpg P\n100.004 200 5 1 2 b.jpg P\n100.004 200 5 1 2 c.jpg P\n")
    cp = read_odm_gcp_list(f)
    assert cp.names == ("P",) and cp.xyz[0, 0] == 100.004
    assert cp.warnings == ("P: X 100.0 (line 2), 100.004 (lines 3, 4); using the median 100.004 m",)
    f.write_text("EPSG:2180\n100 200 5 1 2 a.jpg P\n102 200 5 1 2 b.jpg P\n")
    with pytest.raises(FormatError, match=r"gcp_list.txt:3: P: X 100.0 \(line 2\) and 102.0 \(line 3\)"):
        read_odm_gcp_list(f)


def test_odm_all_zero_heights_warn_and_suggest_a_large_vertical_sigma(tmp_path):
    f = tmp_path / "gcp_list.txt"
    f.write_text("WGS84 UTM 33N\n391000 5817000 0 1 2 a.jpg\n391050 5817000 0 1 2 a.jpg\n")
    cp = read_odm_gcp_list(f)
    assert len(cp.warnings) == 1 and "all 2 GCP heights are exactly 0" in cp.warnings[0]
    assert "--gcp-sigma" in cp.warnings[0]
    # the 0.05 m is a placeholder, and so is a caller's value: the file states no accuracy
    assert not cp.sigma_given and not read_odm_gcp_list(f, sigma_m=0.02).sigma_given
    np.testing.assert_array_equal(cp.is_2d, [False, False])  # 2-D detection is the block's step


def test_opensfm_point_without_altitude_is_2d_and_states_no_accuracy(tmp_path):
    f = tmp_path / "ground_control_points.json"
    f.write_text('{"points": [{"id": "a", "position": {"latitude": 52.5, "longitude": 13.4, "altitude": 30},\n'
                 '  "observations": [{"shot_id": "01.jpg", "projection": [0.1, 0.2]}]},\n'
                 ' {"id": "b", "position": {"latitude": 52.5001, "longitude": 13.4},\n'
                 '  "observations": [{"shot_id": "01.jpg", "projection": [0.0, 0.1]}]}]}\n')
    cp = read_opensfm_gcp(f, sigma_m=0.03)
    assert not cp.sigma_given
    np.testing.assert_array_equal(cp.is_2d, [False, True])
    np.testing.assert_array_equal(cp.sigma, [[0.03, 0.03, 0.03], [0.03, 0.03, np.inf]])
    assert any("point 'b' has no altitude: taken as a 2-D point" in w for w in cp.warnings)


BERLIN_SIZE = (3264, 2448)  # iPhone 4S, opensfm_berlin/PROVENANCE.md


def test_opensfm_berlin_two_positioned_gcps_and_point_1_skipped():
    cp = read_opensfm_gcp(DATA / "berlin_ground_control_points.json")
    assert cp.names == ("0", "3") and cp.crs == "EPSG:4326" and cp.pixels_normalized
    np.testing.assert_array_equal(cp.xyz[0], [13.400703631118825, 52.51926834404209, 14.946108041331172])
    assert len(cp.warnings) == 1 and "point '1'" in cp.warnings[0] and "no position" in cp.warnings[0]
    assert cp.obs_image_name == ("02.jpg", "03.jpg", "02.jpg")
    np.testing.assert_array_equal(cp.obs_line, [16, 23, 59])  # the "shot_id" lines of the file
    np.testing.assert_array_equal(cp.obs_pixels[0], [-0.015689, -0.0625362])
    # by hand, OpenSfM's features.denormalized_image_coordinates: x = n * max(w, h) - 0.5 + w / 2
    # -0.015689 * 3264 - 0.5 + 1632 = 1580.291104; -0.0625362 * 3264 - 0.5 + 1224 = 1019.3818432
    # (top-left pixel centre 0); jaxcal keeps COLMAP's origin (centre 0.5): +0.5
    sizes = {n: BERLIN_SIZE for n in ("01.jpg", "02.jpg", "03.jpg")}
    px = read_opensfm_gcp(DATA / "berlin_ground_control_points.json", image_sizes=sizes)
    assert not px.pixels_normalized
    np.testing.assert_allclose(px.obs_pixels[0], [1580.791104, 1019.8818432], atol=1e-9)
    check_pixels(px, sizes)
    check_pixels(cp, sizes)
    f = cp.local_frame()
    assert f.work_crs.to_epsg() == 32633
    d = np.diff(f.to_local(cp.xyz), axis=0)[0]
    assert 3.0 < np.hypot(d[0], d[1]) < 6.0 and d[2] == pytest.approx(12.859175567515194 - 14.946108041331172)


def test_check_pixels_names_file_line_and_image(tmp_path):
    f = tmp_path / "gcp.txt"
    f.write_text("G1 1 2 3 0.1\nG1 a.jpg 10 20\nG1 dir/b.jpg 700 20\n")
    cp = read_gcp_file(f)
    check_pixels(cp, {"a.jpg": (640, 480)})  # b.jpg unknown: not checked
    with pytest.raises(FormatError, match=r"gcp.txt:3: pixel \(700.0, 20.0\) lies outside image dir/b.jpg "
                                          r"\(640 x 480\)"):
        check_pixels(cp, {"a.jpg": (640, 480), "b.jpg": (640, 480)})


METASHAPE = """<?xml version="1.0" encoding="UTF-8"?>
<document version="1.2.0">
  <chunk label="Chunk 1" enabled="true">
    <cameras>
      <camera id="0" sensor_id="0" label="DSC00001"/>
      <camera id="1" sensor_id="0" label="DSC00002"/>
    </cameras>
    <markers>
      <marker id="0" label="point 1">
        <reference x="340607.768" y="548220.879" z="70.8" enabled="true"/>
      </marker>
      <marker id="1" label="CHK">
        <reference x="340644.813" y="548180.885" z="70" enabled="false"/>
      </marker>
      <marker id="2" label="no ref"/>
    </markers>
    <reference>{wkt}</reference>
    <frames>
      <frame id="0">
        <markers>
          <marker marker_id="0">
            <location camera_id="0" pinned="true" x="1204.5" y="801.25"/>
            <location camera_id="1" pinned="false" x="1000" y="900"/>
          </marker>
          <marker marker_id="1">
            <location camera_id="1" pinned="true" x="10" y="20"/>
          </marker>
        </markers>
      </frame>
    </frames>
  </chunk>
</document>
"""


def test_metashape_markers_hand_written_file(tmp_path):
    import pyproj

    f = tmp_path / "markers.xml"
    f.write_text(METASHAPE.format(wkt=pyproj.CRS.from_epsg(2180).to_wkt()))
    cp = read_control_file(f)
    assert cp.names == ("point 1", "CHK") and cp.crs_obj.to_epsg() == 2180
    assert not cp.sigma_given  # no marker accuracy is read: the sigmas are the reader's default
    np.testing.assert_array_equal(cp.is_2d, [False, False])
    np.testing.assert_array_equal(cp.is_check, [False, True])
    np.testing.assert_array_equal(cp.xyz[1], [340644.813, 548180.885, 70.0])
    assert cp.obs_image_name == ("DSC00001", "DSC00002")
    np.testing.assert_array_equal(cp.obs_pixels, [[1204.5, 801.25], [10, 20]])  # centre 0.5 as COLMAP
    np.testing.assert_array_equal(cp.obs_line, [22, 26])
    assert any("'no ref'" in w for w in cp.warnings)
    assert any("1 unpinned" in w for w in cp.warnings)
    assert len(read_metashape_markers(f, include_unpinned=True).obs_point) == 3
    f.write_text(METASHAPE.format(wkt="nonsense"))
    with pytest.raises(FormatError, match=r"markers.xml:17: unknown coordinate system"):
        read_control_file(f)


def _control_in(p, crs, world, frame_of_world=None):
    """ControlPoints for _toy_problem: GCP i at world[i] (in `crs`), observed in every image."""
    gcp_model = np.array([[-2.0, -2, 0.5], [2, -2, -0.3], [2, 2, 0.2], [-2, 2, 0.0]])
    obs_pt, obs_img, obs_px = [], [], []
    for g in range(4):
        for i in range(4):
            uv, _ = img_from_cam("SIMPLE_PINHOLE", p.intrinsics[0], gcp_model[g] + p.translation[i])
            obs_pt.append(g)
            obs_img.append(f"img{i}.jpg")
            obs_px.append(np.asarray(uv))
    return ControlPoints(("G0", "G1", "G2", "G3"), np.asarray(world, float), np.full((4, 3), 0.02),
                         np.zeros(4, bool), np.array(obs_pt), tuple(obs_img), np.array(obs_px), crs), gcp_model


def test_attach_control_converts_geographic_gcps_with_a_local_frame():
    import pyproj

    p = _toy_problem(np.random.default_rng(2))
    R = np.asarray(so3.exp(np.array([0.0, 0.0, 0.4])))
    gcp_model = _control_in(p, None, np.zeros((4, 3)))[1]
    utm = 3.0 * gcp_model @ R.T + [391000.0, 5818000.0, 40.0]  # UTM 33N, Berlin
    lon, lat = pyproj.Transformer.from_crs(32633, 4326, always_xy=True).transform(utm[:, 0], utm[:, 1])
    cp, _ = _control_in(p, "EPSG:4326", np.stack([lon, lat, utm[:, 2]], -1))
    q = attach_control(p, cp)
    frame = cp.local_frame()
    assert frame.work_crs.to_epsg() == 32633
    np.testing.assert_allclose(q.origin, np.round(utm.mean(0)))
    np.testing.assert_allclose(q.gcp_xyz + q.origin, utm, atol=1e-6)
    np.testing.assert_allclose(q.points[q.gcp_point], q.gcp_xyz, atol=1e-6)
    assert q.meta["control"]["frame"]["work_crs"].startswith("EPSG:32633")
    # an explicit frame in another CRS (EPSG:2180's area does not reach Berlin's 13.4 E, so
    # EPSG:25833 = ETRS89 / UTM 33N): GCPs are transformed into it
    f2 = LocalFrame("EPSG:25833", "EPSG:25833", np.round(utm.mean(0)))
    q2 = attach_control(p, cp, frame=f2)
    x, y = pyproj.Transformer.from_crs(4326, 25833, always_xy=True).transform(lon, lat)
    np.testing.assert_allclose(q2.gcp_xyz + q2.origin, np.stack([x, y, utm[:, 2]], -1), atol=1e-6)
    np.testing.assert_allclose(q2.gcp_xyz, q.gcp_xyz, atol=2.0)  # WGS 84 vs ETRS89: < 1 m (null in PROJ)
    with pytest.raises(ValueError, match="give either origin= or frame="):
        attach_control(p, cp, frame=f2, origin=[0, 0, 0])


def test_attach_control_converts_opensfm_normalized_pixels_with_camera_sizes():
    import dataclasses

    p = _toy_problem(np.random.default_rng(4))
    world = 3.0 * _control_in(p, None, np.zeros((4, 3)))[1] + [441000.0, 4564000.0, 300.0]
    cp, _ = _control_in(p, "WGS84 UTM 17N", world)
    w, h = p.camera_sizes[0]
    norm = dataclasses.replace(cp, obs_pixels=(cp.obs_pixels - [w / 2, h / 2]) / max(w, h),
                               pixels_normalized=True)
    q, qn = attach_control(p, cp), attach_control(p, norm)
    np.testing.assert_allclose(qn.obs_pixels, q.obs_pixels, atol=1e-9)
    np.testing.assert_allclose(qn.points, q.points, atol=1e-6)
    with pytest.raises(ValueError, match="no camera_sizes"):
        attach_control(p.replace(camera_sizes=None), norm)


def test_position_priors_in_a_local_frame_share_the_gcp_frame():
    from jaxcal.io.gcp import attach_position_priors

    p = _toy_problem(np.random.default_rng(3))
    C = -p.translation
    lat = 52.52 + (C[:, 1] - C[0, 1]) * 4 / 111_200
    lon = 13.40 + (C[:, 0] - C[0, 0]) * 4 / (111_200 * np.cos(np.radians(52.52)))
    frame = LocalFrame.for_wgs84(lat, lon, 40.0 + C[:, 2])
    q = attach_position_priors(p, lat, lon, 40.0 + C[:, 2], frame=frame)
    np.testing.assert_allclose(q.position_prior_xyz, frame.from_wgs84(lat, lon, 40.0 + C[:, 2]), atol=1e-9)
    np.testing.assert_array_equal(q.origin, frame.origin)
    assert q.meta["control"]["enu_origin_llh"] is None
    assert q.meta["control"]["frame"]["work_crs"].startswith("EPSG:32633")
    q.validate()
