"""Synthetic block with ground control: the noise of every observation group has the stated
sigma, blunders land where recorded, and an adjustment of the block recovers the truth."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import get_model, img_from_cam
from jaxcal.geometry import so3_np
from jaxcal.sim.control_block import MIN_CONTROL_VIEWS, make_control_block

SEEDS = range(10)


def _within(sample_std, sigma, rel=0.2):
    assert abs(sample_std / sigma - 1) < rel, (sample_std, sigma)


def test_true_markers_are_the_projections_of_the_true_control_points_inside_the_image():
    cb = make_control_block()
    t, c = cb.truth, cb.control
    img = np.array([cb.problem.image_names.index(n) for n in c.obs_image_name])
    R = so3_np.matrix_from_quat(t["quat_wxyz"][img])
    p_cam = np.einsum("kab,kb->ka", R, t["control_xyz"][c.obs_point]) + t["translation"][img]
    uv, valid = img_from_cam(get_model(t["model"]), jnp.asarray(t["intrinsics"]), jnp.asarray(p_cam))
    assert np.all(np.asarray(valid))
    np.testing.assert_allclose(np.asarray(uv), t["marker_pixels"], atol=1e-9)
    w, h = cb.problem.camera_sizes[0]
    assert np.all((t["marker_pixels"] > 0) & (t["marker_pixels"] < [w, h]))


def test_control_points_are_spread_seen_in_three_images_and_checks_come_last():
    cb = make_control_block(num_gcp=9, num_check=4)
    c = cb.control
    assert len(c.names) == 13 and c.crs is None
    assert c.is_check.tolist() == [False] * 9 + [True] * 4
    assert np.all(np.bincount(c.obs_point, minlength=13) >= MIN_CONTROL_VIEWS)
    np.testing.assert_array_equal(c.sigma, np.tile([0.05, 0.05, 0.1], (13, 1)))
    assert set(c.obs_image_name) <= set(cb.problem.image_names)
    # GCPs reach the block corners; no two control points closer than a fifth of the block
    xy = cb.truth["control_xyz"][:, :2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(13) * 1e9
    assert d.min() > 0.2 * np.ptp(xy[:, 0])
    # tie points only in the problem, no GCP priors; shapes the same for every seed
    p = cb.problem
    assert p.gcp_point is None and p.position_prior_xyz is None and p.obs_sigma_px is None
    assert 300 <= p.num_points <= 600 and p.num_images == 18
    q = make_control_block(seed=3).problem
    assert (q.num_points, q.num_observations) == (p.num_points, p.num_observations)


def test_marker_and_tie_residuals_have_the_stated_sigma():
    d_marker, d_tie = [], []
    for seed in SEEDS:
        cb = make_control_block(seed=seed, marker_sigma_px=0.7, tie_sigma_px=0.4)
        d_marker.append(cb.control.obs_pixels - cb.truth["marker_pixels"])
        d_tie.append(cb.problem.obs_pixels - cb.truth["obs_pixels"])
    for d, sigma in ((np.concatenate(d_marker), 0.7), (np.concatenate(d_tie), 0.4)):
        assert abs(d.mean()) < 0.1 * sigma
        _within(d[:, 0].std(), sigma)
        _within(d[:, 1].std(), sigma)


def test_surveyed_and_gnss_coordinates_have_the_stated_sigmas():
    d_gcp, d_pos = [], []
    for seed in SEEDS:
        cb = make_control_block(seed=seed, gcp_sigma_xy_m=0.02, gcp_sigma_z_m=0.05,
                                position_sigma_xy_m=0.03)
        d_gcp.append(cb.control.xyz - cb.truth["control_xyz"])
        d_pos.append(cb.problem.position_prior_xyz - cb.truth["centers"])
        np.testing.assert_array_equal(cb.problem.position_prior_sigma[0], [0.03, 0.03, 0.045])
    d_gcp, d_pos = np.concatenate(d_gcp), np.concatenate(d_pos)
    _within(d_gcp[:, :2].std(), 0.02)
    _within(d_gcp[:, 2].std(), 0.05)
    _within(d_pos[:, :2].std(), 0.03)
    _within(d_pos[:, 2].std(), 0.045)
    assert cb.sigmas == dict(tie_px=1.0, marker_px=1.0, gcp_xy_m=0.02, gcp_z_m=0.05,
                             position_xy_m=0.03, position_z_m=0.045)


def test_the_initial_state_is_off_the_truth_and_the_same_seed_gives_the_same_block():
    a, b, c = make_control_block(seed=4), make_control_block(seed=4), make_control_block(seed=5)
    for name in ("obs_pixels", "points", "translation", "intrinsics"):
        np.testing.assert_array_equal(getattr(a.problem, name), getattr(b.problem, name))
        assert not np.array_equal(getattr(a.problem, name), getattr(c.problem, name))
    np.testing.assert_array_equal(a.control.obs_pixels, b.control.obs_pixels)
    d = np.linalg.norm(a.problem.points - a.truth["points"], axis=1)
    assert 0.1 < np.median(d) < 1.0
    assert not np.allclose(a.problem.intrinsics[0], a.truth["intrinsics"])


def test_a_marker_blunder_lands_on_the_recorded_observation_only():
    clean = make_control_block(seed=2)
    cb = make_control_block(seed=2, blunder={"kind": "marker", "point": 1, "obs": 2, "size_sigma": 8})
    b = cb.blunder
    diff = cb.control.obs_pixels - clean.control.obs_pixels
    changed = np.flatnonzero(np.any(diff != 0, axis=1))
    assert changed.tolist() == [b["index"]]
    assert cb.control.obs_point[b["index"]] == 1 and b["name"] == cb.control.names[1]
    assert b["index"] == np.flatnonzero(cb.control.obs_point == 1)[2]
    assert cb.control.obs_image_name[b["index"]] == b["image"]
    np.testing.assert_allclose(diff[b["index"]], b["offset_px"], atol=1e-9)
    assert np.linalg.norm(b["offset_px"]) == pytest.approx(8 * cb.sigmas["marker_px"])
    np.testing.assert_array_equal(cb.control.xyz, clean.control.xyz)
    np.testing.assert_array_equal(cb.problem.obs_pixels, clean.problem.obs_pixels)


def test_a_gcp_blunder_lands_on_the_recorded_coordinate_only():
    clean = make_control_block(seed=2)
    cb = make_control_block(seed=2, blunder={"kind": "gcp", "point": 2, "axis": 2, "size_sigma": 8})
    diff = cb.control.xyz - clean.control.xyz
    assert np.flatnonzero(diff.ravel()).tolist() == [2 * 3 + 2]
    assert diff[2, 2] == pytest.approx(cb.blunder["offset_m"])
    assert abs(cb.blunder["offset_m"]) == pytest.approx(8 * 0.1)
    np.testing.assert_array_equal(cb.control.obs_pixels, clean.control.obs_pixels)


@pytest.mark.parametrize("blunder", [
    {"kind": "tie", "point": 0, "size_sigma": 8},
    {"kind": "marker", "point": 0, "size_sigma": 8},
    {"kind": "marker", "point": 0, "obs": 99, "size_sigma": 8},
    {"kind": "gcp", "point": 13, "axis": 0, "size_sigma": 8},
    {"kind": "gcp", "point": 0, "axis": 3, "size_sigma": 8},
])
def test_a_blunder_that_names_no_observation_is_an_error(blunder):
    with pytest.raises(ValueError, match="blunder"):
        make_control_block(blunder=blunder)


def test_adjusting_the_block_with_its_gcps_recovers_the_check_points():
    from jaxcal.block.adjust import prepare_block, run_block

    cb = make_control_block(seed=0)
    prep = prepare_block(cb.problem, cb.control, None, marker_sigma_px=cb.sigmas["marker_px"])
    run = run_block(prep)
    assert run.result.summary.termination == "converged"
    assert run.datum.startswith("9 GCPs")
    # checks: triangulated from the adjusted cameras, to the survey noise (0.05 / 0.1 m)
    assert all(run.check_rmse_m[k] < 0.3 for k in "xyz"), run.check_rmse_m
    assert run.result.summary.rms_px < 2.0
