import numpy as np
import pytest

pytest.importorskip("matplotlib")

from jaxcal.report import block_plots as bp  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 1000


# --- binned statistics ---------------------------------------------------------------------


def test_bin_residuals_of_a_constant_field_is_that_constant_everywhere():
    rng = np.random.default_rng(0)
    px = rng.uniform(0, [400, 300], (2000, 2))
    res = np.tile([0.3, -0.2], (2000, 1))
    mean, rms, count = bp.bin_residuals(px, res, 400, 300, bins=(4, 3))
    assert mean.shape == (3, 4, 2) and rms.shape == (3, 4) and count.shape == (3, 4)
    assert count.sum() == 2000
    np.testing.assert_allclose(mean[..., 0], 0.3)
    np.testing.assert_allclose(mean[..., 1], -0.2)
    np.testing.assert_allclose(rms, np.hypot(0.3, 0.2))


def test_bin_residuals_by_hand():
    # 2 x 1 bins over a 10 x 4 sensor: left bin gets (1, 0) and (3, 0), right bin (0, 2)
    px = np.array([[1.0, 1.0], [4.0, 3.0], [10.0, 4.0], [11.0, 1.0], [np.nan, 1.0]])
    res = np.array([[1.0, 0.0], [3.0, 0.0], [0.0, 2.0], [5.0, 5.0], [1.0, 1.0]])
    mean, rms, count = bp.bin_residuals(px, res, 10, 4, bins=(2, 1))
    np.testing.assert_array_equal(count, [[2, 1]])  # x == width is in; outside / NaN dropped
    np.testing.assert_allclose(mean[0, 0], [2.0, 0.0])
    np.testing.assert_allclose(mean[0, 1], [0.0, 2.0])
    np.testing.assert_allclose(rms[0], [np.sqrt(5.0), 2.0])


def test_bin_residuals_rows_run_down_the_image_and_empty_bins_are_nan():
    px = np.array([[5.0, 1.0], [5.0, 9.0]])  # top row, bottom row of a 10 x 10 sensor
    res = np.array([[1.0, 0.0], [0.0, 1.0]])
    mean, rms, count = bp.bin_residuals(px, res, 10, 10, bins=(1, 2))
    np.testing.assert_allclose(mean[0, 0], [1.0, 0.0])
    np.testing.assert_allclose(mean[1, 0], [0.0, 1.0])
    mean, rms, count = bp.bin_residuals(px, res, 10, 10, bins=(3, 3))
    assert count[0, 0] == 0 and np.all(np.isnan(mean[0, 0])) and np.isnan(rms[0, 0])


def test_bin_residuals_of_a_radial_field_point_outward():
    w, h = 600, 400
    gx, gy = np.meshgrid(np.linspace(1, w - 1, 60), np.linspace(1, h - 1, 40))
    px = np.column_stack([gx.ravel(), gy.ravel()])
    res = 0.002 * (px - [w / 2, h / 2])  # barrel-like: grows with the radius, points outward
    mean, rms, count = bp.bin_residuals(px, res, w, h, bins=(6, 4))
    xc = (np.arange(6) + 0.5) * w / 6 - w / 2
    yc = (np.arange(4) + 0.5) * h / 4 - h / 2
    radial = np.stack(np.meshgrid(xc, yc), -1)
    dots = (mean * radial).sum(-1)
    assert np.all(dots > 0)
    cos = dots / (np.linalg.norm(mean, axis=-1) * np.linalg.norm(radial, axis=-1))
    assert np.all(cos > 0.99)
    # corner bins are further out than the central ones
    assert rms[0, 0] > rms[1, 2] and rms[3, 5] > rms[2, 3]


def test_bin_residuals_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="equal shapes"):
        bp.bin_residuals(np.zeros((3, 2)), np.zeros((2, 2)), 10, 10)


def test_grid_median_by_hand():
    xy = np.array([[0.0, 0.0], [1.0, 1.0], [1.5, 0.5], [3.0, 0.2], [4.0, 2.0], [0.5, 3.9]])
    v = np.array([1.0, 5.0, 3.0, 10.0, 7.0, 2.0])
    grid, xe, ye = bp.grid_median(xy, v, 2.0)
    np.testing.assert_allclose(xe, [0.0, 2.0, 4.0])  # max x == 4 falls in the last cell
    np.testing.assert_allclose(ye, [0.0, 2.0, 4.0])
    assert grid.shape == (2, 2)
    assert grid[0, 0] == 3.0  # median of 1, 5, 3
    assert grid[0, 1] == 10.0
    assert grid[1, 1] == 7.0  # (4, 2) lies on the upper edge: cell [2, 4) in y
    assert grid[1, 0] == 2.0
    grid, _, _ = bp.grid_median(xy[:4], [1.0, 4.0, 2.0, 9.0], 2.0)  # even count: mean of middle
    assert grid[0, 0] == 2.0 and grid.shape == (1, 2)


def test_grid_median_of_a_constant_is_that_constant_and_empty_cells_are_nan():
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 100, (500, 2))
    xy = xy[(xy[:, 0] < 40) | (xy[:, 0] > 60)]  # a gap in the middle
    xy = np.vstack([xy, [[0.0, 0.0], [100.0, 100.0]]])  # edges from 0 to 100 m
    grid, xe, ye = bp.grid_median(xy, np.full(len(xy), 4.0), 10.0)
    finite = np.isfinite(grid)
    np.testing.assert_array_equal(grid[finite], 4.0)
    assert np.all(np.isnan(grid[:, 4:6]))  # cells 40..60 m hold no point
    np.testing.assert_allclose(xe, np.arange(11) * 10.0)


def test_default_cell_is_a_fortieth_of_the_extent():
    assert bp.default_cell_m(np.array([[0.0, 0.0], [400.0, 100.0]])) == 10.0
    assert bp.default_cell_m(np.zeros((3, 2))) == 1.0


# --- figures -------------------------------------------------------------------------------


def test_plot_residual_field_writes_a_png(tmp_path):
    rng = np.random.default_rng(2)
    px = rng.uniform(0, [400, 300], (600, 2))
    px = px[~((px[:, 0] > 350) & (px[:, 1] < 50))]
    px = np.vstack([px, [[390.0, 10.0], [395.0, 20.0], [380.0, 40.0]]])  # a bin with 3 obs
    res = 0.004 * (px - [200, 150]) + rng.normal(0, 0.1, px.shape)
    assert bp.bin_residuals(px, res, 400, 300, (8, 6))[2][0, 7] == 3
    out = bp.plot_residual_field(px, res, 400, 300, tmp_path / "field.png", bins=(8, 6))
    assert out == tmp_path / "field.png"
    assert_png(out)
    zero = bp.plot_residual_field(px, np.zeros_like(res), 400, 300, tmp_path / "zero.png")
    assert_png(zero)


def test_plot_per_image_rms_writes_a_png(tmp_path):
    names = [f"IMG_{k:04d}.JPG" for k in range(12)]
    rms = np.linspace(0.3, 1.4, 12)[::-1]
    rms[4] = np.nan
    out = bp.plot_per_image_rms(names, rms, np.arange(12) * 100 + 50, tmp_path / "rms.png")
    assert_png(out)
    many = bp.plot_per_image_rms([f"i{k}" for k in range(150)], np.random.default_rng(0).random(150),
                                 np.full(150, 300), tmp_path / "many.png")
    assert_png(many)


def test_plot_correlation_matrix_writes_a_png(tmp_path):
    names = ["fx", "cx", "cy", "k1", "k2"]
    c = np.eye(5)
    c[3, 4] = c[4, 3] = -0.95
    c[0, 3] = c[3, 0] = 0.4
    c[1, 2] = c[2, 1] = np.nan
    assert_png(bp.plot_correlation_matrix(names, c, tmp_path / "corr.png"))


def test_plot_overlap_map_writes_a_png(tmp_path):
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 200, (3000, 2)) + [440000.0, 4560000.0]
    n_img = rng.integers(2, 12, 3000)
    cams = np.stack(np.meshgrid(np.linspace(0, 200, 8), np.linspace(0, 200, 6)), -1).reshape(-1, 2)
    cams = cams + [440000.0, 4560000.0]
    ctrl = np.array([[440020.0, 4560020.0], [440180.0, 4560030.0], [440100.0, 4560100.0]])
    out = bp.plot_overlap_map(xy, n_img, cams, tmp_path / "overlap.png", control_xy=ctrl,
                              control_roles=["gcp", "gcp", "check"],
                              control_names=["G1", "G2", "C1"])
    assert_png(out)
    assert_png(bp.plot_overlap_map(xy, n_img, cams, tmp_path / "o2.png", cell_m=25.0))


def test_plot_control_residuals_writes_a_png(tmp_path):
    xy = np.array([[0.0, 0.0], [100.0, 10.0], [50.0, 80.0], [20.0, 60.0]])
    d = np.array([[0.01, -0.02, 0.03], [-0.005, 0.0, -0.04], [0.0, 0.0, 0.0],
                  [0.02, 0.01, 0.01]])
    out = bp.plot_control_residuals(["G1", "G2", "C1", "C2"], ["gcp", "gcp", "check", "check"],
                                    xy, d, tmp_path / "ctrl.png")
    assert_png(out)
    assert_png(bp.plot_control_residuals(["G1"], ["gcp"], xy[:1], d[:1], tmp_path / "one.png"))


def test_plot_position_residuals_writes_a_png(tmp_path):
    rng = np.random.default_rng(4)
    cams = rng.uniform(0, 300, (40, 2))
    d = rng.normal(0, [1.5, 1.5, 3.0], (40, 3))
    assert_png(bp.plot_position_residuals(cams, d, tmp_path / "pos.png"))


@pytest.mark.parametrize("amplitude", [0.05, 0.5])  # mm and m colourbars
def test_plot_height_difference_writes_a_png(tmp_path, amplitude):
    rng = np.random.default_rng(5)
    xy = rng.uniform(-100, 100, (4000, 2))
    dz = amplitude * (1 - (xy**2).sum(1) / 2e4)  # a dome
    out = bp.plot_height_difference(xy, dz, tmp_path / f"dz{amplitude}.png",
                                    "self-calibration minus fixed intrinsics")
    assert_png(out)


def test_plot_height_difference_of_a_flat_difference_writes_a_png(tmp_path):
    xy = np.random.default_rng(6).uniform(0, 10, (50, 2))
    assert_png(bp.plot_height_difference(xy, np.zeros(50), tmp_path / "flat.png", "zero",
                                         cell_m=2.0))


def test_plot_strategy_intrinsics_writes_a_png(tmp_path):
    strategies = ["fixed", "self-cal", "self-cal + GCP"]
    names = ["fx", "cx", "cy", "k1", "k2"]
    values = np.array([[3000.0, 2000.0, 1500.0, -0.1, 0.01],
                       [3003.0, 2001.0, 1499.0, -0.11, 0.012],
                       [3001.0, 2000.5, 1499.5, -0.105, np.nan]])
    sigmas = np.array([[np.nan, np.nan, np.nan, 0.0, 0.0],
                       [0.5, 0.3, 0.3, 0.001, 0.0005],
                       [0.4, 0.2, 0.2, 0.001, np.nan]])
    assert_png(bp.plot_strategy_intrinsics(strategies, names, values, sigmas,
                                           tmp_path / "intr.png"))


def test_plot_check_errors_writes_a_png(tmp_path):
    r = np.array([[0.02, 0.03, 0.08], [0.015, 0.02, 0.03], [np.nan, np.nan, np.nan]])
    assert_png(bp.plot_check_errors(["a", "b", "no checks"], r, tmp_path / "check.png"))
