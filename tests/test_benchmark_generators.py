"""The BAL benchmark's problem generators (benchmarks/uav_grid.py, synthetic_bal.permute_bal):
the UAV grid has the flight plan's overlap and the configured pixel noise under jaxcal's own
BAL camera model; the unordered collection is the ordered one under new labels."""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ under a plain `pytest`

from benchmarks import uav_grid
from benchmarks.bal import ARRAY_KEYS, GENERATED
from benchmarks.synthetic_bal import make_named, make_unordered, permute_bal

STRIPS, PER_STRIP = 5, 20  # "uav-grid-100"


def _points_cam(cameras, points, camera_index, point_index):
    """P = R(r) X + t per observation, the rotation by scipy (independent of the generators)."""
    cam = cameras[camera_index]
    return Rotation.from_rotvec(cam[:, :3]).apply(points[point_index]) + cam[:, 3:6]


def _bal_cost(cameras, points, camera_index, point_index, pixels):
    """0.5 sum |pixel - f (1 + k1 r^2 + k2 r^4) p|^2, p = -P[:2] / P_z: numpy Snavely."""
    P = _points_cam(cameras, points, camera_index, point_index)
    p = -P[:, :2] / P[:, 2:]
    r2 = np.sum(p**2, axis=1)
    f, k1, k2 = cameras[camera_index, 6:].T
    return 0.5 * float(np.sum(((f * (1 + k1 * r2 + k2 * r2**2))[:, None] * p - pixels) ** 2))


@pytest.fixture(scope="module")
def grid():
    return uav_grid.make_uav_grid(STRIPS, PER_STRIP, seed=0)


def test_uav_grid_size_and_layout(grid):
    n_cam = STRIPS * PER_STRIP
    assert grid["cameras"].shape == grid["true_cameras"].shape == (n_cam, 9)
    n_pt = len(grid["points"])
    assert grid["true_points"].shape == (n_pt, 3)
    assert n_pt == uav_grid.DEFAULTS["points_per_image"] * n_cam  # no point lacks a second image here
    ci, pi = grid["camera_index"], grid["point_index"]
    assert ci.dtype == pi.dtype == np.int64 and grid["pixels"].shape == (len(ci), 2)
    assert set(np.unique(ci)) == set(range(n_cam)) and set(np.unique(pi)) == set(range(n_pt))
    assert np.all(np.diff(ci) >= 0)  # ordered by camera, as BAL files are
    assert len(np.unique(ci * n_pt + pi)) == len(ci)  # one observation per (image, point)
    assert GENERATED["uav-grid-100"][0](0)["pixels"].shape == grid["pixels"].shape


def test_uav_grid_overlap(grid):
    p = grid["params"]
    geo = uav_grid.block_geometry(STRIPS, PER_STRIP)
    assert geo["interior_images_per_point"] == pytest.approx(12.5)  # 1 / ((1 - 0.8) (1 - 0.6))
    assert geo["base_m"] == pytest.approx(0.2 * geo["footprint_along_m"])
    assert geo["strip_spacing_m"] == pytest.approx(0.4 * geo["footprint_across_m"])
    track = uav_grid.images_per_point(grid)
    assert track.min() >= 2
    # predicted from the geometry: flat ground at the points' mean clearance below the cameras,
    # the lens's footprint and the 10 px margin; the terrain, tilts and position jitter spread
    # it by a few per cent
    clearance = p["flying_height_m"] - grid["true_points"][:, 2].mean()
    expected = uav_grid.expected_images_per_point(STRIPS, PER_STRIP, clearance_m=clearance,
                                                  margin_px=p["margin_px"])
    assert 10.5 < expected < 12.5
    assert 0.95 * expected <= track.mean() <= 1.05 * expected
    # interior points (a footprint away from the block's edges) see ~12.5 images
    x, y = grid["true_points"][:, 0], grid["true_points"][:, 1]
    inner = ((x > geo["footprint_along_m"]) & (x < geo["block_length_m"] - geo["footprint_along_m"])
             & (y > geo["footprint_across_m"] / 2) & (y < geo["block_width_m"] - geo["footprint_across_m"] / 2))
    assert inner.sum() > 200
    assert 11.5 <= track[inner].mean() <= 13.5


def test_uav_grid_observations_in_front_and_inside(grid):
    w, h = grid["image_size"]
    args = (grid["camera_index"], grid["point_index"])
    assert np.all(_points_cam(grid["true_cameras"], grid["true_points"], *args)[:, 2] < 0)
    assert np.all(_points_cam(grid["cameras"], grid["points"], *args)[:, 2] < 0)  # the start too
    px = grid["pixels"]
    assert np.all(np.abs(px[:, 0]) <= w / 2) and np.all(np.abs(px[:, 1]) <= h / 2)
    # the frame is used: observations reach its edges
    assert np.abs(px[:, 0]).max() > 0.95 * w / 2 and np.abs(px[:, 1]).max() > 0.95 * h / 2


def test_uav_grid_truth_reprojects_with_configured_noise(grid):
    import jax.numpy as jnp

    from jaxcal.camera import img_from_cam

    ci, pi = grid["camera_index"], grid["point_index"]
    points_cam = _points_cam(grid["true_cameras"], grid["true_points"], ci, pi)
    uv, valid = img_from_cam("BAL", jnp.asarray(grid["true_cameras"][ci, 6:]), jnp.asarray(points_cam))
    assert bool(np.all(np.asarray(valid)))
    r = np.asarray(uv) - grid["pixels"]
    noise = grid["params"]["noise_px"]
    assert np.sqrt(np.mean(r**2)) == pytest.approx(noise, rel=0.1)
    assert abs(float(r.mean())) < 0.05 * noise
    # the start is off by tens of px (the dome, biased intrinsics, noise)
    start = np.sqrt(2 * _bal_cost(*(grid[k] for k in ARRAY_KEYS)) / r.size)
    assert 10 * noise < start < 200


def test_uav_grid_deterministic():
    a = uav_grid.make_uav_grid(2, 5, seed=3)
    b = uav_grid.make_uav_grid(2, 5, seed=3)
    c = uav_grid.make_uav_grid(2, 5, seed=4)
    for k in (*ARRAY_KEYS, "true_cameras", "true_points"):
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["cameras"], c["cameras"])
    with pytest.raises(TypeError, match="unknown"):
        uav_grid.make_uav_grid(2, 5, overlap=0.7)


def test_uav_grid_cross_strips():
    """Cross strips are flown along +-y after the block, evenly spaced over its length, at the
    block's base; without them the block is the same problem draw for draw."""
    strips, per, n_cross = 3, 8, 2
    plain = uav_grid.make_uav_grid(strips, per, seed=1)
    np.testing.assert_array_equal(plain["cameras"],
                                  uav_grid.make_uav_grid(strips, per, seed=1, cross_strips=0)["cameras"])
    g = uav_grid.block_geometry(strips, per)
    per_cross = int(round(g["block_width_m"] / g["base_m"])) + 1
    c = uav_grid.make_uav_grid(strips, per, seed=1, cross_strips=n_cross)
    n0 = strips * per
    assert c["true_cameras"].shape == (n0 + n_cross * per_cross, 9)
    R = Rotation.from_rotvec(c["true_cameras"][:, :3]).as_matrix()
    forward = np.einsum("nji,j->ni", R, [0.0, 1.0, 0.0])  # the image's y axis in the world
    centres = -np.einsum("nji,nj->ni", R, c["true_cameras"][:, 3:6])
    assert np.all(np.abs(forward[:n0, 0]) > 0.99)  # the block's strips run along x
    cross = forward[n0:].reshape(n_cross, per_cross, 3)
    assert np.all(cross[0, :, 1] > 0.99) and np.all(cross[1, :, 1] < -0.99)  # +y, then back
    xy = centres[n0:, :2].reshape(n_cross, per_cross, 2)
    np.testing.assert_allclose(xy[:, :, 0].mean(1), [0.0, g["block_length_m"]], atol=1.0)
    np.testing.assert_allclose(np.abs(np.diff(xy[0, :, 1])), g["base_m"], atol=2.0)
    # every cross image sees points, and the points' tracks grow
    seen = np.bincount(c["camera_index"], minlength=len(c["cameras"]))
    assert seen[n0:].min() > 0
    assert uav_grid.images_per_point(c).mean() > uav_grid.images_per_point(plain).mean()


def test_named_shapes_are_the_generator_with_their_settings():
    spec = uav_grid.SHAPES["square-footprint-80-60"][1]
    a = uav_grid.make_shape(spec, points_per_image=5)
    assert tuple(a["image_size"]) == (3000, 3000) and len(a["cameras"]) == spec[0] * spec[1]
    assert a["params"]["forward_overlap"] == spec[2] and a["params"]["side_overlap"] == spec[3]
    assert {f"uav-{n}" for n in uav_grid.SHAPES if n != "grid-3000"} <= set(GENERATED)


def test_unordered_is_the_ordered_problem_relabelled():
    ordered = make_named("synthetic-50")
    unordered = make_unordered(50)
    np.testing.assert_array_equal(unordered["pixels"], GENERATED["unordered-50"][0](0)["pixels"])
    n_cam, n_pt = len(ordered["cameras"]), len(ordered["points"])
    cp, pp = unordered["camera_perm"], unordered["point_perm"]
    assert sorted(cp) == list(range(n_cam)) and sorted(pp) == list(range(n_pt))
    assert np.mean(cp == np.arange(n_cam)) < 0.2 and np.mean(pp == np.arange(n_pt)) < 0.01
    np.testing.assert_array_equal(unordered["cameras"], ordered["cameras"][cp])
    np.testing.assert_array_equal(unordered["true_points"], ordered["true_points"][pp])
    # the same observations: (original camera, original point, pixel) as multisets
    key = lambda ci, pi: ci * n_pt + pi  # noqa: E731
    o = np.argsort(key(ordered["camera_index"], ordered["point_index"]))
    u = np.argsort(key(cp[unordered["camera_index"]], pp[unordered["point_index"]]))
    np.testing.assert_array_equal(key(cp[unordered["camera_index"]], pp[unordered["point_index"]])[u],
                                  key(ordered["camera_index"], ordered["point_index"])[o])
    np.testing.assert_array_equal(unordered["pixels"][u], ordered["pixels"][o])
    # no input order keeps the strip's locality: consecutive cameras are far apart
    centre_x = lambda cams: -Rotation.from_rotvec(cams[:, :3]).inv().apply(cams[:, 3:6])[:, 0]  # noqa: E731
    assert np.median(np.abs(np.diff(centre_x(unordered["true_cameras"])))) > 5.0
    assert np.median(np.abs(np.diff(centre_x(ordered["true_cameras"])))) < 1.5
    # permutation invariance of the cost, at the start and at the truth
    cost = lambda d, c, p: _bal_cost(d[c], d[p], d["camera_index"], d["point_index"], d["pixels"])  # noqa: E731
    for c, p in (("cameras", "points"), ("true_cameras", "true_points")):
        assert cost(unordered, c, p) == pytest.approx(cost(ordered, c, p), rel=1e-12)


def test_permute_bal_keeps_a_uav_grid_cost(grid):
    shuffled = permute_bal(grid, seed=7)
    assert _bal_cost(*(shuffled[k] for k in ARRAY_KEYS)) == pytest.approx(_bal_cost(*(grid[k] for k in ARRAY_KEYS)),
                                                                          rel=1e-12)
