"""COLMAP import/export: projection parity with pycolmap, exact round trips, bad input."""

from __future__ import annotations

import filecmp
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from jaxcal.camera import img_from_cam  # noqa: E402
from jaxcal.geometry import so3  # noqa: E402
from jaxcal.io import FormatError  # noqa: E402
from jaxcal.io.colmap import COLMAP_MODEL_NAMES, convert_params, read_colmap, write_colmap  # noqa: E402

CUP = Path(__file__).parents[1] / "data" / "colmap" / "cup"

# Plausible parameters per model (pycolmap's defaults for focal/pp, small distortion).
EXTRA = {
    "SIMPLE_RADIAL": [0.03], "RADIAL": [0.03, -0.01], "OPENCV": [0.03, -0.01, 1e-3, -5e-4],
    "OPENCV_FISHEYE": [0.03, -0.01, 2e-3, -1e-3],
    "FULL_OPENCV": [0.03, -0.01, 1e-3, -5e-4, 2e-3, 0.01, -5e-3, 1e-3], "FOV": [0.8],
    "SIMPLE_RADIAL_FISHEYE": [0.03], "RADIAL_FISHEYE": [0.03, -0.01],
    "THIN_PRISM_FISHEYE": [0.03, -0.01, 1e-3, -5e-4, 2e-3, -1e-3, 1e-3, -2e-3],
    "RAD_TAN_THIN_PRISM_FISHEYE": [0.03, -0.01, 2e-3, -1e-3, 5e-4, -2e-4, 1e-3, -5e-4, 1e-3, -2e-3,
                                   5e-4, -5e-4],
    "SIMPLE_DIVISION": [-0.05], "DIVISION": [-0.05], "EUCM": [0.6, 1.1],
}


def _params(name, width=640, height=480):
    cam = pycolmap.Camera.create_from_model_name(1, name, 500.0, width, height)
    p = np.asarray(cam.params, dtype=np.float64)
    if name in EXTRA:
        n = len(EXTRA[name])
        p[len(p) - n:] = EXTRA[name]
    if name.startswith(("PINHOLE", "OPENCV", "FULL", "FOV", "THIN", "RAD_TAN", "DIVISION", "EUCM",
                        "FISHEYE")):
        p[1] = 510.0  # fy != fx catches swapped focal lengths
    if name != "EQUIRECTANGULAR":
        p[cam.principal_point_idxs()] += (3.25, -2.5)  # off-centre principal point
    return p


def _synthetic_model(tmp: Path, name: str, num_rigs=1, cams_per_rig=1, frames=3, points=30,
                     params=None, noise_px=0.0) -> Path:
    opts = pycolmap.SyntheticDatasetOptions(
        num_rigs=num_rigs, num_cameras_per_rig=cams_per_rig, num_frames_per_rig=frames,
        num_points3D=points, camera_model_id=getattr(pycolmap.CameraModelId, name),
        camera_params=list(_params(name) if params is None else params), camera_width=640,
        camera_height=480)
    rec = pycolmap.synthesize_dataset(opts)
    if noise_px:
        pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(point2D_stddev=noise_px), rec)
    tmp.mkdir(parents=True, exist_ok=True)
    rec.write_binary(str(tmp))
    return tmp


def _points_cam(rng, n=50):
    xy = rng.uniform(-0.5, 0.5, (n, 2))
    z = rng.uniform(0.5, 3.0, (n, 1))
    return np.concatenate([xy * z, z], -1)


@pytest.mark.colmap
@pytest.mark.parametrize("name", COLMAP_MODEL_NAMES)
def test_imported_params_project_like_pycolmap_img_from_cam(name, tmp_path):
    model_dir = _synthetic_model(tmp_path / name, name, frames=2, points=12)
    problem = read_colmap(model_dir)
    assert problem.model == name
    cam = pycolmap.Reconstruction(str(model_dir)).cameras[1]
    np.testing.assert_array_equal(problem.intrinsics[0], np.asarray(cam.params))
    pts = _points_cam(np.random.default_rng(0))
    want = cam.img_from_cam(pts)
    got, valid = img_from_cam(name, problem.intrinsics[0], pts)
    assert np.all(np.asarray(valid))
    np.testing.assert_allclose(np.asarray(got), want, rtol=0, atol=1e-8)


@pytest.fixture(scope="module")
def synthetic_opencv(tmp_path_factory):
    return _synthetic_model(tmp_path_factory.mktemp("opencv"), "OPENCV", num_rigs=2, frames=4,
                            points=60, noise_px=0.5)


def test_imported_poses_and_points_reproduce_colmap_observations(tmp_path):
    model_dir = _synthetic_model(tmp_path, "OPENCV", num_rigs=2, frames=3, points=40)
    p = read_colmap(model_dir)
    R = np.asarray(so3.matrix_from_quat(p.quat_wxyz))[p.obs_image]
    pc = np.einsum("kij,kj->ki", R, p.points[p.obs_point]) + p.translation[p.obs_image]
    uv, _ = img_from_cam(p.model, p.intrinsics[p.image_camera[p.obs_image]], pc)
    np.testing.assert_allclose(np.asarray(uv), p.obs_pixels, rtol=0, atol=1e-8)


def test_cup_model_reads_with_counts_matching_pycolmap():
    p = read_colmap(CUP)
    rec = pycolmap.Reconstruction(str(CUP))
    assert (p.num_cameras, p.num_images, p.num_points) == (rec.num_cameras(), rec.num_reg_images(),
                                                           rec.num_points3D())
    assert p.num_observations == rec.compute_num_observations()
    assert p.model == "SIMPLE_PINHOLE"
    m = p.meta["colmap"]
    pid = int(m["point3D_ids"][5])
    np.testing.assert_array_equal(m["colors"][5], rec.points3D[pid].color)
    assert m["errors"][5] == rec.points3D[pid].error


@pytest.mark.parametrize("fmt", ["bin", "txt"])
def test_round_trip_without_adjustment_is_lossless(fmt, tmp_path):
    src = tmp_path / "src"
    rec = pycolmap.Reconstruction(str(CUP))
    src.mkdir()
    (rec.write_binary if fmt == "bin" else rec.write_text)(str(src))
    p = read_colmap(src)
    write_colmap(p, tmp_path / "out", fmt)
    for name in ("cameras", "images", "points3D", "rigs", "frames"):
        assert filecmp.cmp(src / f"{name}.{fmt}", tmp_path / "out" / f"{name}.{fmt}", shallow=False), name
    q = read_colmap(tmp_path / "out")
    for f in ("intrinsics", "quat_wxyz", "translation", "points", "obs_pixels"):
        np.testing.assert_allclose(getattr(q, f), getattr(p, f), rtol=0, atol=1e-12)


def test_multi_sensor_rig_round_trips_and_keeps_rig_layout(synthetic_opencv, tmp_path):
    p = read_colmap(synthetic_opencv)
    assert p.meta["colmap"]["multi_sensor"] is False
    model_dir = _synthetic_model(tmp_path / "rig", "PINHOLE", num_rigs=1, cams_per_rig=2, frames=3)
    p = read_colmap(model_dir)
    assert p.meta["colmap"]["multi_sensor"] is True and p.num_images == 6
    write_colmap(p, tmp_path / "out", "txt")
    a, b = pycolmap.Reconstruction(str(model_dir)), pycolmap.Reconstruction(str(tmp_path / "out"))
    assert str(a.rigs) == str(b.rigs)
    for iid in a.images:
        np.testing.assert_allclose(a.images[iid].cam_from_world().matrix(),
                                   b.images[iid].cam_from_world().matrix(), rtol=0, atol=1e-12)


def test_write_without_reference_builds_a_model_pycolmap_reads(synthetic_opencv, tmp_path):
    p = read_colmap(synthetic_opencv)
    p = p.replace(meta={"pixel_origin": "colmap"}, points=p.points + 0.01)
    write_colmap(p, tmp_path / "new", "bin")
    rec = pycolmap.Reconstruction(str(tmp_path / "new"))
    assert rec.num_reg_images() == p.num_images and rec.num_points3D() == p.num_points
    q = read_colmap(tmp_path / "new")
    np.testing.assert_array_equal(q.points, p.points)
    np.testing.assert_array_equal(q.obs_pixels, p.obs_pixels)


def test_adjusted_write_updates_geometry_and_errors(tmp_path):
    p = read_colmap(CUP)
    moved = p.replace(points=p.points * 1.001, intrinsics=p.intrinsics * 1.0005)
    write_colmap(moved, tmp_path / "adj", "bin")
    rec = pycolmap.Reconstruction(str(tmp_path / "adj"))
    pid = int(p.meta["colmap"]["point3D_ids"][0])
    np.testing.assert_array_equal(rec.points3D[pid].xyz, moved.points[0])
    assert rec.points3D[pid].error != p.meta["colmap"]["errors"][0]


def test_opencv_pixel_origin_shifts_principal_point_and_pixels_by_half_a_pixel(tmp_path):
    a = read_colmap(CUP)
    b = read_colmap(CUP, pixel_origin="opencv")
    np.testing.assert_allclose(b.intrinsics[:, 1:] - a.intrinsics[:, 1:], -0.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.obs_pixels - a.obs_pixels, -0.5, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(b.intrinsics[:, 0], a.intrinsics[:, 0])
    write_colmap(b, tmp_path / "o", "bin")
    c = read_colmap(tmp_path / "o")
    np.testing.assert_allclose(c.intrinsics, a.intrinsics, rtol=0, atol=1e-12)


def test_mixed_models_raise_with_a_conversion_hint_and_convert_exactly_on_request(tmp_path):
    src = _synthetic_model(tmp_path / "m", "SIMPLE_RADIAL", num_rigs=2, frames=2)
    rec = pycolmap.Reconstruction(str(src))
    cam = rec.cameras[2]
    old = pycolmap.Camera(cam.todict())
    cam.model = pycolmap.CameraModelId.OPENCV
    cam.params = convert_params(old.params, "SIMPLE_RADIAL", "OPENCV")
    rec.write_binary(str(src))
    with pytest.raises(FormatError, match=r"OPENCV.*model='OPENCV'"):
        read_colmap(src)
    p = read_colmap(src, model="auto")
    assert p.model == "OPENCV"
    pts = _points_cam(np.random.default_rng(1))
    cam1 = pycolmap.Reconstruction(str(src)).cameras[1]
    got, _ = img_from_cam("OPENCV", p.intrinsics[0], pts)
    np.testing.assert_allclose(np.asarray(got), cam1.img_from_cam(pts), rtol=0, atol=1e-8)


@pytest.mark.parametrize("src,dst", [("SIMPLE_PINHOLE", "FULL_OPENCV"), ("RADIAL", "OPENCV"),
                                     ("RADIAL_FISHEYE", "OPENCV_FISHEYE"),
                                     ("SIMPLE_DIVISION", "DIVISION"), ("SIMPLE_FISHEYE", "FISHEYE")])
def test_exact_model_conversions_keep_the_projection(src, dst):
    p = _params(src)
    q = convert_params(p, src, dst)
    pts = _points_cam(np.random.default_rng(2))
    a, _ = img_from_cam(src, p, pts)
    b, _ = img_from_cam(dst, q, pts)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- bad input


@pytest.fixture()
def cup_copy(tmp_path):
    dst = tmp_path / "cup"
    shutil.copytree(CUP, dst)
    return dst


def test_missing_directory_and_missing_file_name_the_path(tmp_path, cup_copy):
    with pytest.raises(FormatError, match="does not exist"):
        read_colmap(tmp_path / "nope")
    (cup_copy / "points3D.bin").unlink()
    with pytest.raises(FormatError, match=r"missing \['points3D.bin'\]"):
        read_colmap(cup_copy)


@pytest.mark.parametrize("name", ["cameras.bin", "images.bin", "points3D.bin"])
def test_truncated_binary_names_file_and_record(name, cup_copy):
    data = (cup_copy / name).read_bytes()
    (cup_copy / name).write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(FormatError, match=rf"{name}.*truncated"):
        read_colmap(cup_copy)


def test_unknown_camera_model_id_names_the_camera(cup_copy):
    data = bytearray((cup_copy / "cameras.bin").read_bytes())
    camera_id = struct.unpack_from("<I", data, 8)[0]
    struct.pack_into("<i", data, 12, 42)
    (cup_copy / "cameras.bin").write_bytes(bytes(data))
    with pytest.raises(FormatError, match=rf"cameras.bin.*camera {camera_id} has unknown camera model id 42"):
        read_colmap(cup_copy)


def _txt_model(tmp_path):
    src = tmp_path / "txt"
    src.mkdir()
    pycolmap.Reconstruction(str(CUP)).write_text(str(src))
    return src


def test_image_referencing_a_missing_camera_is_named(tmp_path):
    src = _txt_model(tmp_path)
    lines = (src / "images.txt").read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s and not s.startswith("#"))
    tok = lines[k].split()
    tok[8] = "999"
    lines[k] = " ".join(tok)
    (src / "images.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=rf"images.txt:{k + 1}: image {tok[0]} .*camera 999"):
        read_colmap(src)


def test_track_referencing_a_missing_image_is_named(tmp_path):
    src = _txt_model(tmp_path)
    lines = (src / "points3D.txt").read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s and not s.startswith("#"))
    tok = lines[k].split()
    tok[8] = "4242"
    lines[k] = " ".join(tok)
    (src / "points3D.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=rf"points3D.txt:{k + 1}: point3D {tok[0]}: track references image 4242"):
        read_colmap(src)


def test_wrong_param_count_in_text_names_line_and_model(tmp_path):
    src = _txt_model(tmp_path)
    lines = (src / "cameras.txt").read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s and not s.startswith("#"))
    lines[k] = lines[k] + " 0.1"
    (src / "cameras.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=rf"cameras.txt:{k + 1}: camera \d+: expected 3 params for SIMPLE_PINHOLE, got 4"):
        read_colmap(src)


def test_corrupt_count_header_is_reported_not_allocated(cup_copy):
    data = bytearray((cup_copy / "points3D.bin").read_bytes())
    struct.pack_into("<Q", data, 0, 2**40)
    (cup_copy / "points3D.bin").write_bytes(bytes(data))
    with pytest.raises(FormatError, match="points3D.bin.*header claims"):
        read_colmap(cup_copy)


def test_write_adds_the_local_origin_back(tmp_path):
    p = read_colmap(CUP)
    origin = np.array([441000.0, 4564000.0, 300.0])
    R = np.asarray(so3.matrix_from_quat(p.quat_wxyz))
    local = p.replace(points=p.points - origin, translation=p.translation + R @ origin, origin=origin)
    write_colmap(local, tmp_path / "geo", "bin")
    q = read_colmap(tmp_path / "geo")
    np.testing.assert_allclose(q.points, p.points, rtol=0, atol=1e-9 * np.abs(origin).max())
    np.testing.assert_allclose(q.translation, p.translation, rtol=0, atol=1e-9 * np.abs(origin).max())
