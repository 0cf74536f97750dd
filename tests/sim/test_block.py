"""Simulator geometry: flight plans, visibility, observations, control layouts, noise."""

import numpy as np
import pytest

from jaxcal.sim import BlockDesign, CameraSpec, NoiseSpec, Terrain, draw_noise, make_problem, simulate_block
from jaxcal.sim.block import _normalized, flight_plan, nadir_world_from_cam, tilt_in_camera
from jaxcal.sim.control import check_grid, gcp_layout

SMALL = BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=250, check_per_side=4)


@pytest.fixture(scope="module")
def block():
    return simulate_block(SMALL.replace(oblique_every=4))


def test_nadir_camera_looks_down_with_image_top_forward():
    R = nadir_world_from_cam(np.deg2rad(30.0))
    assert np.allclose(R[:, 2], [0, 0, -1])
    fwd = np.array([np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30)), 0])
    assert np.allclose(-R[:, 1], fwd)  # y_cam points down the image = backwards
    assert np.isclose(np.linalg.det(R), 1.0)


@pytest.mark.parametrize("direction_deg", [0.0, 90.0, 180.0, 270.0])
def test_tilt_in_camera_tilts_the_axis_by_the_angle_towards_the_direction(direction_deg):
    T = tilt_in_camera(np.deg2rad(30.0), np.deg2rad(direction_deg))
    z = T @ [0, 0, 1.0]
    assert np.isclose(np.degrees(np.arccos(z[2])), 30.0)
    a = np.deg2rad(direction_deg)
    u = np.array([np.sin(a), -np.cos(a)])
    assert np.allclose(z[:2] / np.linalg.norm(z[:2]), u)


def test_station_spacing_matches_the_forward_and_side_overlap():
    d = SMALL
    centres, _, groups = flight_plan(d)
    across, along = d.camera.footprint_m(d.height_m)
    step = np.linalg.norm(np.diff(centres[:, :2], axis=0), axis=1)
    assert np.min(step) <= (1 - d.forward_overlap) * along + 1e-9
    ys = np.unique(np.round(centres[:, 1], 6))
    assert np.max(np.diff(ys)) <= (1 - d.side_overlap) * across + 1e-9
    assert np.allclose(centres[:, 2], d.height_m)
    assert set(groups) == {"nadir"}


def test_obliques_are_tilted_by_the_design_angle_and_counted(block):
    from jaxcal.geometry import so3

    R = np.asarray(so3.matrix_from_quat(block.quat_wxyz))  # cam_from_world
    axis_world = R[:, 2, :]  # optical axis in world = third row of R_cw
    tilt = np.degrees(np.arccos(np.clip(-axis_world[:, 2], -1, 1)))
    g = np.array(block.image_group)
    assert np.allclose(tilt[g == "nadir"], 0.0, atol=1e-9)
    assert np.allclose(tilt[g == "oblique"], SMALL.oblique_tilt_deg)
    n_nadir = (g == "nadir").sum()
    assert (g == "oblique").sum() == len(range(0, n_nadir, 4))


def test_observations_match_cv2_project_points(block):
    cv2 = pytest.importorskip("cv2")
    from jaxcal.geometry import so3

    p = block.intrinsics  # FULL_OPENCV: fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6
    K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])
    dist = np.array([p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11]])
    R = np.asarray(so3.matrix_from_quat(block.quat_wxyz))
    for i in (0, block.num_images // 2, block.num_images - 1):
        sel = block.obs_image == i
        rvec, _ = cv2.Rodrigues(R[i])
        uv, _ = cv2.projectPoints(block.points[block.obs_point[sel]], rvec, block.translation[i], K, dist)
        np.testing.assert_allclose(uv[:, 0], block.obs_pixels[sel], atol=1e-6)


def test_every_observation_is_inside_the_frame_and_the_field_of_view(block):
    from jaxcal.geometry import so3

    cam = block.design.camera
    u, v = block.obs_pixels.T
    assert np.all((u >= 0) & (u <= cam.width_px) & (v >= 0) & (v <= cam.height_px))
    R = np.asarray(so3.matrix_from_quat(block.quat_wxyz))
    xy = _normalized(R, block.translation, block.points)[block.obs_image, block.obs_point]
    r_frame = 0.5 * np.hypot(cam.width_px, cam.height_px) / cam.focal_px
    assert np.max(np.hypot(*xy.T)) <= 1.15 * r_frame  # no polynomial fold-over points


def test_tracks_are_at_least_min_track_long_and_control_is_seen_twice(block):
    counts = np.bincount(block.obs_point, minlength=block.num_points)
    n_special = len(block.gcp_point) + len(block.check_xyz)
    assert counts[n_special:].min() >= SMALL.min_track
    assert counts[:n_special].min() >= 2
    assert np.bincount(block.check_obs_point).min() >= 2


def test_points_lie_on_the_terrain():
    t = Terrain(kind="undulating", amplitude_m=5.0, wavelength_m=100.0)
    b = simulate_block(SMALL.replace(terrain=t))
    np.testing.assert_allclose(b.points[:, 2], t.height(b.points[:, 0], b.points[:, 1]))
    np.testing.assert_allclose(b.check_xyz[:, 2], t.height(*b.check_xyz[:, :2].T))


def test_cross_strips_double_grid_and_second_height_add_their_images():
    base = simulate_block(SMALL)
    cross = simulate_block(SMALL.replace(cross_strips=2))
    high = simulate_block(SMALL.replace(second_height_m=120.0))
    assert cross.image_group.count("cross") > 0 and cross.image_group.count("nadir") == base.num_images
    hi = np.array(high.image_group) == "high"
    assert hi.sum() > 0 and np.allclose(high.centers[hi, 2], 120.0)


@pytest.mark.parametrize("layout,n", [("none", 0), ("corners", 4), ("corners_centre", 5), ("perimeter", 8), ("grid", 9)])
def test_gcp_layouts_have_their_counts_inside_the_area(layout, n):
    g = gcp_layout(layout, 200, 100, n=9, inset_m=5)
    assert g.shape == (n, 2)
    assert np.all(np.abs(g[:, 0]) <= 95 + 1e-9) and np.all(np.abs(g[:, 1]) <= 45 + 1e-9)


def test_unknown_gcp_layout_names_the_valid_ones():
    with pytest.raises(ValueError, match="corners_centre"):
        gcp_layout("diagonal", 100, 100)


def test_check_grid_is_regular_and_centred():
    c = check_grid(100, 100, n_per_side=5)
    assert c.shape == (25, 2) and np.allclose(c.mean(0), 0)


def test_noise_draws_have_the_requested_sigma_and_outlier_count(block):
    nz = NoiseSpec(sigma_px=0.7, outlier_fraction=0.05, position_sigma_m=0.03)
    d = draw_noise(block, nz, 3)
    big = np.abs(d["obs"]).max(1) > 8
    n_tie = np.sum(block.obs_point >= len(block.gcp_point) + len(block.check_xyz))
    assert big.sum() == round(0.05 * n_tie)
    assert np.isclose(d["obs"][~big].std(), 0.7, rtol=0.1)
    assert np.isclose(d["position"][:, 2].std(), 1.5 * 0.03, rtol=0.35)
    p = make_problem(block, nz, seed=3)
    p.validate()
    assert np.all(np.isfinite(p.position_prior_sigma))
    assert p.gcp_xyz.shape == (4, 3)


def test_same_seed_gives_the_same_block_and_noise():
    a, b = simulate_block(SMALL), simulate_block(SMALL)
    np.testing.assert_array_equal(a.obs_pixels, b.obs_pixels)
    np.testing.assert_array_equal(draw_noise(a, NoiseSpec(), 5)["obs"], draw_noise(b, NoiseSpec(), 5)["obs"])


def test_camera_spec_rejects_parameters_its_model_lacks():
    with pytest.raises(ValueError, match="k3"):
        CameraSpec(model="OPENCV").params()


def test_bad_design_values_are_named():
    with pytest.raises(ValueError, match="forward_overlap"):
        BlockDesign(forward_overlap=1.2)


def test_metashape_frame_camera_spec_projects_like_full_opencv():
    from jaxcal.camera import img_from_cam

    pts = np.array([[0.3, -0.2, 1.0], [0.7, 0.45, 1.0], [-0.6, 0.3, 1.0]])
    a = np.asarray(img_from_cam("FULL_OPENCV", CameraSpec().params(), pts)[0])
    b = np.asarray(img_from_cam("METASHAPE_FRAME", CameraSpec(model="METASHAPE_FRAME").params(), pts)[0])
    np.testing.assert_allclose(a, b, atol=1e-9)
