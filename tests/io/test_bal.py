"""BAL reader/writer: parsing against an independent token parse, the Ladybug-49 initial cost
against the SciPy-cookbook figure, exact round trips, and clear errors for bad files."""

from __future__ import annotations

import bz2
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.camera import img_from_cam
from jaxcal.geometry import so3
from jaxcal.io import FormatError, read_bal, write_bal

DATA = Path(__file__).resolve().parents[1] / "data" / "bal"
TINY = DATA / "tiny.txt"
LADYBUG = DATA / "problem-49-7776-pre.txt.bz2"
FIELDS = ("intrinsics", "image_camera", "quat_wxyz", "translation", "points", "obs_pixels", "obs_image",
          "obs_point")


def _tokens(path):
    """Independent parse: all whitespace-separated tokens of the (decompressed) file."""
    opener = bz2.open if str(path).endswith(".bz2") else open
    with opener(path, "rt") as f:
        tok = f.read().split()
    n_cam, n_pt, n_obs = (int(t) for t in tok[:3])
    obs = np.array(tok[3 : 3 + 4 * n_obs], dtype=float).reshape(n_obs, 4)
    vals = np.array(tok[3 + 4 * n_obs :], dtype=float)
    return n_cam, n_pt, n_obs, obs, vals[: 9 * n_cam].reshape(n_cam, 9), vals[9 * n_cam :].reshape(n_pt, 3)


def _rodrigues_matrix(r):
    """Rotation matrices (n, 3, 3) from angle-axis rows, Rodrigues' formula in numpy."""
    th = np.linalg.norm(r, axis=1)[:, None, None]
    k = r / th[:, :, 0]
    K = np.zeros((len(r), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - np.transpose(K, (0, 2, 1))
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def _snavely_cost(cams, pts, obs):
    """0.5 sum r^2 of the Snavely projection written from the BAL description (numpy)."""
    ci, pi = obs[:, 0].astype(int), obs[:, 1].astype(int)
    P = np.einsum("nij,nj->ni", _rodrigues_matrix(cams[ci, :3]), pts[pi]) + cams[ci, 3:6]
    p = -P[:, :2] / P[:, 2:3]
    r2 = np.sum(p * p, 1)
    uv = (cams[ci, 6] * (1 + cams[ci, 7] * r2 + cams[ci, 8] * r2**2))[:, None] * p
    return 0.5 * np.sum((uv - obs[:, 2:]) ** 2)


def _write_lines(tmp_path, lines, name="bad.txt"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def ladybug():
    return read_bal(LADYBUG, points_behind="keep")


def test_read_bal_tiny_matches_an_independent_token_parse():
    n_cam, n_pt, n_obs, obs, cams, pts = _tokens(TINY)
    p = read_bal(TINY)
    assert (p.model, p.num_images, p.num_cameras, p.num_points, p.num_observations) == ("BAL", n_cam, n_cam, n_pt, n_obs)
    np.testing.assert_array_equal(p.image_camera, np.arange(n_cam))
    np.testing.assert_array_equal(p.obs_image, obs[:, 0].astype(int))
    np.testing.assert_array_equal(p.obs_point, obs[:, 1].astype(int))
    np.testing.assert_array_equal(p.obs_pixels, obs[:, 2:])
    np.testing.assert_array_equal(p.translation, cams[:, 3:6])
    np.testing.assert_array_equal(p.intrinsics, cams[:, 6:9])
    np.testing.assert_array_equal(p.points, pts)
    R = np.asarray(so3.matrix_from_quat(p.quat_wxyz))
    np.testing.assert_allclose(R, _rodrigues_matrix(cams[:, :3]), atol=1e-15)
    p.validate()


def test_ladybug_header_and_first_values_are_read():
    p = read_bal(LADYBUG, points_behind="keep")
    assert (p.num_images, p.num_points, p.num_observations) == (49, 7776, 31843)
    # first lines of the file (PROVENANCE.md): "0 0 -3.326500e+02 2.620900e+02", camera 0 block
    np.testing.assert_array_equal(p.obs_pixels[0], [-3.326500e02, 2.620900e02])
    assert (p.obs_image[1], p.obs_point[1]) == (1, 0)
    np.testing.assert_array_equal(p.translation[0], [-3.4093839577186584e-02, -1.0751387104921525e-01,
                                                     1.1202240291236032e00])
    np.testing.assert_array_equal(p.intrinsics[0], [3.9975152639358436e02, -3.1770643852803579e-07,
                                                    5.8820490534594022e-13])


def test_ladybug_initial_cost_matches_the_scipy_cookbook(ladybug):
    _, _, _, obs, cams, pts = _tokens(LADYBUG)
    numpy_cost = _snavely_cost(cams, pts, obs)
    assert abs(numpy_cost - 8.5091e05) < 0.5e1  # cookbook prints 8.5091e+05 (5 significant digits)
    # jaxcal's BAL model on the reader's quaternions reproduces the numpy projection
    p = ladybug
    p_cam = so3.quat_rotate(jnp.asarray(p.quat_wxyz[p.obs_image]), jnp.asarray(p.points[p.obs_point]))
    p_cam = p_cam + p.translation[p.obs_image]
    uv, valid = img_from_cam("BAL", jnp.asarray(p.intrinsics[p.image_camera[p.obs_image]]), p_cam)
    r = np.asarray(uv) - p.obs_pixels
    ci, pi = obs[:, 0].astype(int), obs[:, 1].astype(int)
    P = np.einsum("nij,nj->ni", _rodrigues_matrix(cams[ci, :3]), pts[pi]) + cams[ci, 3:6]
    np.testing.assert_array_equal(np.asarray(valid), P[:, 2] < 0)
    v = np.asarray(valid)
    per_obs = 0.5 * np.sum(r**2, 1)
    ref = _snavely_cost(cams, pts, obs[v])
    np.testing.assert_allclose(per_obs[v].sum(), ref, rtol=1e-12)


def test_points_behind_all_their_cameras_are_an_error_or_dropped():
    with pytest.raises(FormatError, match=r"problem-49-7776-pre.txt.bz2:\d+: point 47 is behind all 2 cameras"):
        read_bal(LADYBUG)
    d = read_bal(LADYBUG, points_behind="drop")
    assert len(d.meta["dropped_points"]) == 10 and d.meta["dropped_observations"] == 31
    assert (d.num_points, d.num_observations) == (7776 - 10, 31843 - 31)
    p_cam = np.asarray(so3.quat_rotate(d.quat_wxyz[d.obs_image], d.points[d.obs_point])) + d.translation[d.obs_image]
    assert np.all(p_cam[:, 2] < 0)
    d.validate()


@pytest.mark.parametrize("suffix", [".txt", ".txt.bz2"])
def test_read_write_read_round_trip_is_exact(ladybug, tmp_path, suffix):
    out = tmp_path / f"rt{suffix}"
    write_bal(out, ladybug)
    again = read_bal(out, points_behind="keep")
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(again, name), getattr(ladybug, name), err_msg=name)
    np.testing.assert_array_equal(again.meta["bal_angle_axis"], ladybug.meta["bal_angle_axis"])


def test_changed_rotations_are_written_as_their_angle_axis(tmp_path):
    p = read_bal(TINY)
    dq = np.asarray(so3.quat_from_axis_angle(np.array([[0.1, -0.2, 0.3]] * p.num_images)))
    q = np.asarray(so3.quat_multiply(dq, p.quat_wxyz))
    write_bal(tmp_path / "moved.txt", p.replace(quat_wxyz=q))
    again = read_bal(tmp_path / "moved.txt", points_behind="keep")
    np.testing.assert_allclose(np.asarray(so3.matrix_from_quat(again.quat_wxyz)),
                               np.asarray(so3.matrix_from_quat(q)), atol=1e-15)


def test_write_bal_refuses_other_camera_models(tmp_path):
    p = read_bal(TINY)
    with pytest.raises(ValueError, match="'BAL'.*model 'PINHOLE'"):
        write_bal(tmp_path / "x.txt", p.replace(model="PINHOLE"))
    assert not (tmp_path / "x.txt").exists()


def _tiny_lines():
    return TINY.read_text().splitlines()


def _bad(kind):
    lines = _tiny_lines()
    if kind == "short_obs_line":
        lines[4] = "1 1 3.0"
        return lines, r"bad.txt:5: observation 3 of 10.*expected 4 values.*got 3 \(got '1 1 3.0'\)"
    if kind == "not_a_number":
        lines[2] = "1 0 -2.3e+01 2.3x+01"
        return lines, r"bad.txt:3: observation pixel is not a number \(got '2.3x\+01'\)"
    if kind == "float_index":
        lines[2] = "1.5 0 1.0 2.0"
        return lines, r"bad.txt:3: camera index must be an integer \(got '1.5'\)"
    if kind == "camera_out_of_range":
        lines[6] = "3 1 1.0 2.0"
        return lines, r"bad.txt:7: camera index 3 out of range.*3 cameras \(valid 0..2\)"
    if kind == "point_out_of_range":
        lines[6] = "2 -1 1.0 2.0"
        return lines, r"bad.txt:7: point index -1 out of range"
    if kind == "truncated":
        return lines[:-4], r"bad.txt:\d+: truncated file: expected 39 parameter values.*found 35"
    if kind == "truncated_obs":
        return lines[:6], r"observation 5 of 10.*got 0|file ends after 5 of 10 observations"
    if kind == "extra_value":
        return lines + ["1.0"], r"bad.txt:51: unexpected value after the last point.*\(got '1.0'\)"
    if kind == "nan_parameter":
        lines[11 + 6] = "nan"  # camera 0, f
        return lines, r"bad.txt:18: camera 0 value 'f' is not finite \(got 'nan'\)"
    if kind == "inf_pixel":
        lines[1] = "0 0 inf 1.0"
        return lines, r"bad.txt:2: observation 0 pixel is not finite"
    if kind == "empty_problem":
        return ["0 0 0"], r"bad.txt:1: empty problem: 0 cameras"
    if kind == "bad_header":
        lines[0] = "3 4"
        return lines, r"bad.txt:1: expected a header of 3 integers"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["short_obs_line", "not_a_number", "float_index", "camera_out_of_range",
                                  "point_out_of_range", "truncated", "truncated_obs", "extra_value",
                                  "nan_parameter", "inf_pixel", "empty_problem", "bad_header"])
def test_bad_files_raise_format_error_naming_file_line_and_token(tmp_path, kind):
    lines, pattern = _bad(kind)
    path = _write_lines(tmp_path, lines)
    with pytest.raises(FormatError, match=pattern) as info:
        read_bal(path)
    assert isinstance(info.value, ValueError) and info.value.path == str(path)


def test_missing_file_and_corrupt_bz2_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.txt does not exist"):
        read_bal(tmp_path / "nope.txt")
    bad = tmp_path / "bad.txt.bz2"
    bad.write_bytes(b"not bzip2 data")
    with pytest.raises(FormatError, match="bad.txt.bz2: cannot decompress"):
        read_bal(bad)
