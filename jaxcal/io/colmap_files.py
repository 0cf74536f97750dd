"""The files of a COLMAP sparse model, checked before pycolmap reads them, and pycolmap's view of
the model: `load_reconstruction` raises `jaxcal.io.FormatError` naming the file and the entity
(camera, image, point) so that pycolmap's C++ errors never surface without context.
Conventions in `jaxcal.io.colmap`.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from ._errors import FormatError

INVALID_POINT3D_ID = 2**64 - 1

# COLMAP model ids (colmap/sensor/models.h), listed so that error messages and binary checks need
# no pycolmap call; the parameter counts are asked of pycolmap itself.
COLMAP_MODEL_NAMES = (
    "SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE",
    "FULL_OPENCV", "FOV", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "THIN_PRISM_FISHEYE",
    "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_DIVISION", "DIVISION", "SIMPLE_FISHEYE", "FISHEYE",
    "EUCM", "EQUIRECTANGULAR",
)


def _colmap_num_params(model_name: str) -> int:
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    cam = pycolmap.Camera.create_from_model_name(1, model_name, 1.0, 2, 2)
    return len(cam.params)



def _find_format(model_dir: Path) -> str:
    if not model_dir.is_dir():
        raise FormatError(model_dir, None, "COLMAP model directory does not exist (expected a folder "
                          "with cameras.bin/images.bin/points3D.bin or the .txt files)")
    names = ("cameras", "images", "points3D")
    for fmt in ("bin", "txt"):
        if all((model_dir / f"{n}.{fmt}").is_file() for n in names):
            return fmt
    have = sorted(p.name for p in model_dir.iterdir())
    for fmt in ("bin", "txt"):
        present = [n for n in names if (model_dir / f"{n}.{fmt}").is_file()]
        if present:
            missing = [f"{n}.{fmt}" for n in names if n not in [p for p in present]]
            raise FormatError(model_dir, None, f"incomplete COLMAP model: missing {missing} "
                              f"(folder holds {have})")
    raise FormatError(model_dir, None, f"not a COLMAP sparse model: no cameras/images/points3D "
                      f".bin or .txt files (folder holds {have})")


class _Reader:
    """Bounds-checked little-endian reader over a binary file, naming the file on truncation."""

    def __init__(self, path: Path):
        self.path = path
        self.buf = path.read_bytes()
        self.pos = 0

    def take(self, fmt: str, what: str):
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.buf):
            raise FormatError(self.path, None, f"file is truncated at byte {self.pos} of "
                              f"{len(self.buf)} while reading {what}; re-export the model")
        out = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += size
        return out

    def skip(self, nbytes: int, what: str):
        if nbytes < 0 or self.pos + nbytes > len(self.buf):
            raise FormatError(self.path, None, f"file is truncated at byte {self.pos} of "
                              f"{len(self.buf)} while reading {what} ({nbytes} bytes expected); "
                              f"re-export the model")
        self.pos += nbytes

    def count(self, what: str, item_bytes: int) -> int:
        (n,) = self.take("<Q", f"the number of {what}")
        if n * item_bytes > len(self.buf):
            raise FormatError(self.path, None, f"header claims {n} {what}, more than the file's "
                              f"{len(self.buf)} bytes can hold: corrupt or not a COLMAP file")
        return n

    def finish(self):
        if self.pos != len(self.buf):
            raise FormatError(self.path, None, f"{len(self.buf) - self.pos} unexpected trailing bytes "
                              f"after the last record: corrupt file or wrong COLMAP version")


def _check_camera(path, line, camera_id, model, width, height, n_params, seen):
    if camera_id in seen:
        raise FormatError(path, line, f"camera {camera_id} is defined twice")
    if width <= 0 or height <= 0:
        raise FormatError(path, line, f"camera {camera_id} has image size {width}x{height}; "
                          f"width and height must be positive")
    want = _colmap_num_params(model)
    if n_params != want:
        raise FormatError(path, line, f"camera {camera_id}: expected {want} params for {model}, "
                          f"got {n_params}")
    seen[camera_id] = model


def _scan_binary(model_dir: Path) -> dict:
    """Walk cameras/images/points3D.bin; return ids and counts for the cross-reference checks."""
    cams: dict[int, str] = {}
    r = _Reader(model_dir / "cameras.bin")
    for _ in range(r.count("cameras", 24)):
        camera_id, model_id, width, height = r.take("<IiQQ", "a camera record")
        if not 0 <= model_id < len(COLMAP_MODEL_NAMES):
            raise FormatError(r.path, None, f"camera {camera_id} has unknown camera model id "
                              f"{model_id}; COLMAP model ids are 0..{len(COLMAP_MODEL_NAMES) - 1} "
                              f"({', '.join(f'{i}={n}' for i, n in enumerate(COLMAP_MODEL_NAMES))})")
        model = COLMAP_MODEL_NAMES[model_id]
        n = _colmap_num_params(model)
        r.skip(8 * n, f"the {n} params of camera {camera_id} ({model})")
        _check_camera(r.path, None, camera_id, model, width, height, n, cams)
    r.finish()

    images: dict[int, int] = {}
    names: dict[int, str] = {}
    point_refs: list[tuple[int, np.ndarray]] = []
    r = _Reader(model_dir / "images.bin")
    for _ in range(r.count("images", 72)):
        (image_id,) = r.take("<I", "an image id")
        r.skip(56, f"the pose of image {image_id}")
        (camera_id,) = r.take("<I", f"the camera id of image {image_id}")
        end = r.buf.find(b"\0", r.pos)
        if end < 0:
            raise FormatError(r.path, None, f"image {image_id}: name is not terminated: truncated file")
        name = r.buf[r.pos:end].decode("utf-8", "replace")
        r.pos = end + 1
        (n2d,) = r.take("<Q", f"the number of points2D of image {image_id} ({name})")
        start = r.pos
        r.skip(24 * n2d, f"the {n2d} points2D of image {image_id} ({name})")
        if camera_id not in cams:
            raise FormatError(r.path, None, f"image {image_id} ({name}) references camera "
                              f"{camera_id}, which cameras.bin does not define (cameras: "
                              f"{sorted(cams)[:10]}{'...' if len(cams) > 10 else ''})")
        if image_id in images:
            raise FormatError(r.path, None, f"image {image_id} ({name}) is defined twice")
        images[image_id] = n2d
        names[image_id] = name
        rec = np.frombuffer(r.buf, dtype=np.uint64, count=3 * n2d, offset=start).reshape(-1, 3)
        ids = rec[:, 2]
        point_refs.append((image_id, ids[ids != INVALID_POINT3D_ID]))
    r.finish()

    points: set[int] = set()
    r = _Reader(model_dir / "points3D.bin")
    for _ in range(r.count("points3D", 51)):
        (point_id,) = r.take("<Q", "a point3D id")
        r.skip(24 + 3 + 8, f"point3D {point_id}")
        (n_track,) = r.take("<Q", f"the track length of point3D {point_id}")
        start = r.pos
        r.skip(8 * n_track, f"the track of point3D {point_id}")
        track = np.frombuffer(r.buf, dtype=np.uint32, count=2 * n_track, offset=start).reshape(-1, 2)
        _check_track(r.path, None, point_id, track, images, names)
        points.add(point_id)
    r.finish()
    _check_point_refs(model_dir / "images.bin", point_refs, points, names)
    return {"cameras": cams, "images": images}


def _check_track(path, line, point_id, track, images, names):
    for image_id, idx in track:
        image_id, idx = int(image_id), int(idx)
        if image_id not in images:
            raise FormatError(path, line, f"point3D {point_id}: track references image {image_id}, "
                              f"which the images file does not define")
        if idx >= images[image_id]:
            raise FormatError(path, line, f"point3D {point_id}: track references point2D {idx} of "
                              f"image {image_id} ({names[image_id]}), which has only "
                              f"{images[image_id]} points2D")


def _check_point_refs(path, point_refs, points, names):
    for image_id, ids in point_refs:
        for pid in ids:
            if int(pid) not in points:
                raise FormatError(path, None, f"image {image_id} ({names[image_id]}) observes "
                                  f"point3D {int(pid)}, which the points3D file does not define")


def _data_lines(path: Path):
    with open(path, encoding="utf-8") as f:
        for i, line in enumerate(f, 1):
            yield i, line.rstrip("\r\n")


def _floats(path, line, tokens, what):
    try:
        return [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise FormatError(path, line, f"expected numbers for {what}", token=bad) from None


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _int(path, line, token, what) -> int:
    try:
        return int(token)
    except ValueError:
        raise FormatError(path, line, f"expected an integer {what}", token=token) from None


def _scan_text(model_dir: Path) -> dict:
    cams: dict[int, str] = {}
    path = model_dir / "cameras.txt"
    for ln, line in _data_lines(path):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.split()
        if len(tok) < 4:
            raise FormatError(path, ln, "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]", token=s)
        camera_id = _int(path, ln, tok[0], "camera id")
        model = tok[1]
        if model not in COLMAP_MODEL_NAMES:
            raise FormatError(path, ln, f"camera {camera_id} has unknown camera model; COLMAP models "
                              f"are {list(COLMAP_MODEL_NAMES)}", token=model)
        w, h = _int(path, ln, tok[2], "width"), _int(path, ln, tok[3], "height")
        _floats(path, ln, tok[4:], f"the params of camera {camera_id}")
        _check_camera(path, ln, camera_id, model, w, h, len(tok) - 4, cams)

    images: dict[int, int] = {}
    names: dict[int, str] = {}
    point_refs = []
    path = model_dir / "images.txt"
    lines = list(_data_lines(path))
    k = 0
    while k < len(lines):
        ln, line = lines[k]
        k += 1
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.split(None, 9)
        if len(tok) < 10:
            raise FormatError(path, ln, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME", token=s)
        image_id = _int(path, ln, tok[0], "image id")
        _floats(path, ln, tok[1:8], f"the pose of image {image_id}")
        camera_id = _int(path, ln, tok[8], f"camera id of image {image_id}")
        name = tok[9]
        if camera_id not in cams:
            raise FormatError(path, ln, f"image {image_id} ({name}) references camera {camera_id}, "
                              f"which cameras.txt does not define")
        if image_id in images:
            raise FormatError(path, ln, f"image {image_id} ({name}) is defined twice")
        if k < len(lines):
            ln2, pts_line = lines[k]
            k += 1
        else:
            ln2, pts_line = ln + 1, ""
        pt = pts_line.split()
        if len(pt) % 3:
            raise FormatError(path, ln2, f"image {image_id} ({name}): POINTS2D line must hold "
                              f"triples X Y POINT3D_ID, got {len(pt)} tokens")
        vals = _floats(path, ln2, pt, f"the points2D of image {image_id}")
        ids = np.asarray(vals[2::3], dtype=np.int64)
        images[image_id] = len(pt) // 3
        names[image_id] = name
        point_refs.append((image_id, ids[ids >= 0]))

    points: set[int] = set()
    path = model_dir / "points3D.txt"
    for ln, line in _data_lines(path):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.split()
        if len(tok) < 8 or (len(tok) - 8) % 2:
            raise FormatError(path, ln, "expected POINT3D_ID X Y Z R G B ERROR TRACK[] "
                              "(pairs IMAGE_ID POINT2D_IDX)", token=s[:80])
        point_id = _int(path, ln, tok[0], "point3D id")
        _floats(path, ln, tok[1:8], f"point3D {point_id}")
        track = np.asarray([_int(path, ln, t, f"track entry of point3D {point_id}") for t in tok[8:]],
                           dtype=np.int64).reshape(-1, 2)
        if np.any(track < 0):
            raise FormatError(path, ln, f"point3D {point_id}: negative id in its track")
        _check_track(path, ln, point_id, track, images, names)
        points.add(point_id)
    _check_point_refs(model_dir / "images.txt", point_refs, points, names)
    return {"cameras": cams, "images": images}


def load_reconstruction(model_dir: str | os.PathLike):
    """Check the files of a COLMAP sparse model and read it with pycolmap.

    Returns (pycolmap.Reconstruction, format "bin" | "txt"). Raises FormatError naming the file
    and entity for missing files, truncated or corrupt binaries, unknown camera models, images
    referencing missing cameras and tracks referencing missing images or points2D.
    """
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    model_dir = Path(model_dir)
    fmt = _find_format(model_dir)
    try:
        (_scan_binary if fmt == "bin" else _scan_text)(model_dir)
    except UnicodeDecodeError as e:
        raise FormatError(model_dir, None, f"a .txt file is not UTF-8 text: {e}") from None
    rec = pycolmap.Reconstruction()
    try:
        if fmt == "bin":
            rec.read_binary(str(model_dir))
        else:
            rec.read_text(str(model_dir))
    except Exception as e:  # pycolmap raises bare RuntimeError/ValueError from C++ checks
        raise FormatError(model_dir, None, f"pycolmap could not read the {fmt} model (rigs/frames "
                          f"files included): {type(e).__name__}: {str(e).strip()[:300]}") from None
    return rec, fmt


def pycolmap_sensor(rig, cam_id):
    """The pycolmap sensor_t of camera `cam_id` among `rig`'s non-reference sensors."""
    for sid in rig.non_ref_sensors:
        if int(sid.id) == int(cam_id):
            return sid
    raise KeyError(cam_id)
