"""COLMAP sparse models (pycolmap 4.x) <-> `jaxcal.ba.BundleProblem`.

Conventions
* Camera models: a COLMAP model maps to the jaxcal model of the same name and the same
  parameter order (``"OPENCV"``: fx, fy, cx, cy, k1, k2, p1, p2), so parameters are copied as is.
  A problem holds one model: a model whose cameras use several models raises FormatError unless
  ``model=`` names a model that all of them embed into exactly (``model="auto"`` picks the most
  general one present), e.g. SIMPLE_RADIAL (f, cx, cy, k) -> OPENCV (f, f, cx, cy, k, 0, 0, 0).
* Pixel origin: COLMAP puts the centre of the top-left pixel at (0.5, 0.5) and jaxcal projects
  with u = fx * x + cx and no shift, so with ``pixel_origin="colmap"`` (default) COLMAP's
  parameters and 2D points are used unchanged. ``pixel_origin="opencv"`` moves both the
  principal point and every observation by -0.5 px (top-left pixel centre at (0, 0));
  `write_colmap` undoes whichever shift `problem.meta["pixel_origin"]` records.
* Poses: COLMAP's cam_from_world (quaternion stored x, y, z, w by pycolmap, w, x, y, z in files)
  becomes ``quat_wxyz`` / ``translation``. Only registered images (with a pose) are read.
* Rigs and frames (COLMAP 4): a model with multi-sensor rigs is read as a rig problem
  (``problem.rig``, `jaxcal.ba.RigLayout`: one sensor per (rig, camera), one frame per frame
  id; each image's pose is sensor_from_rig @ rig_from_world) and written back as frames and
  sensor_from_rig. With ``rigs=False`` (and for single-sensor rigs) every image is an
  independent pose cam_from_world; a multi-sensor model read so writes the frame pose from the
  reference sensor's image and keeps sensor_from_rig.
* Everything without a BundleProblem field lives in ``problem.meta["colmap"]``: COLMAP ids of
  cameras, images and points, point colours (uint8 RGB) and mean reprojection errors (px),
  each observation's point2D index, every image's full keypoint list, the source directory and
  format, and the rig layout.
* World coordinates: `problem.origin` (when set, e.g. after attaching GCPs) is added back on
  write: X = X_local + origin, t = t_local - R origin.

Bad input raises `jaxcal.io.FormatError` naming the file and the entity (camera, image, point),
checked here before pycolmap sees the files so that its C++ errors never surface without context.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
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

# Exact embeddings: model A is model B with B's remaining parameters at zero. Value: for each
# parameter of B, the name of A's parameter that fills it (None = 0).
_FOCAL = {"f": ("f",), "fx": ("fx", "f"), "fy": ("fy", "f")}
_EMBEDS = {
    "SIMPLE_PINHOLE": ("PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV"),
    "PINHOLE": ("OPENCV", "FULL_OPENCV"),
    "SIMPLE_RADIAL": ("RADIAL", "OPENCV", "FULL_OPENCV"),
    "RADIAL": ("OPENCV", "FULL_OPENCV"),
    "OPENCV": ("FULL_OPENCV",),
    "SIMPLE_RADIAL_FISHEYE": ("RADIAL_FISHEYE", "OPENCV_FISHEYE"),
    "RADIAL_FISHEYE": ("OPENCV_FISHEYE",),
    "SIMPLE_FISHEYE": ("FISHEYE",),
    "SIMPLE_DIVISION": ("DIVISION",),
}


def _colmap_num_params(model_name: str) -> int:
    import pycolmap

    cam = pycolmap.Camera.create_from_model_name(1, model_name, 1.0, 2, 2)
    return len(cam.params)


def convert_params(params, src: str, dst: str) -> np.ndarray:
    """Parameters of model `src` expressed exactly in model `dst` (which must embed `src`).

    Names are matched (k -> k1, f -> fx and fy); parameters `src` lacks are zero. ValueError when
    `dst` cannot represent `src` exactly.
    """
    from ..camera import get_model

    params = np.asarray(params, dtype=np.float64)
    if src == dst:
        return params.copy()
    if dst not in _EMBEDS.get(src, ()):
        raise ValueError(f"Camera model {src} cannot be converted exactly to {dst}; exact "
                         f"conversions from {src}: {list(_EMBEDS.get(src, ()))}.")
    ms, md = get_model(src), get_model(dst)
    src_names = list(ms.param_names)
    out = np.zeros(params.shape[:-1] + (md.num_params,))
    for j, name in enumerate(md.param_names):
        cands = _FOCAL.get(name, (name,))
        if name == "k1":
            cands = ("k1", "k")
        for c in cands:
            if c in src_names:
                out[..., j] = params[..., src_names.index(c)]
                break
    return out


def _most_general(models: list[str]) -> str | None:
    for cand in models:
        if all(m == cand or cand in _EMBEDS.get(m, ()) for m in models):
            return cand
    for cand in ("FULL_OPENCV", "OPENCV", "RADIAL", "OPENCV_FISHEYE", "FISHEYE", "DIVISION"):
        if all(m == cand or cand in _EMBEDS.get(m, ()) for m in models):
            return cand
    return None


# ----------------------------------------------------------------------------- file checks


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
    import pycolmap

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


# ----------------------------------------------------------------------------- read


def read_colmap(model_dir, *, pixel_origin: str = "colmap", model: str | None = None,
                rigs: bool = True):
    """Read a COLMAP sparse model (binary or text, COLMAP 4 rigs/frames) into a BundleProblem.

    Args:
      model_dir: folder with cameras/images/points3D (.bin or .txt), or a pycolmap.Reconstruction.
      pixel_origin: "colmap" (default: parameters and pixels as COLMAP has them, top-left pixel
        centre at (0.5, 0.5)) or "opencv" (shifted by -0.5 px, top-left pixel centre at (0, 0)).
      model: the jaxcal model for every camera; None requires all cameras to share one model,
        "auto" picks the most general model present, a name converts every camera exactly.
      rigs: a model with multi-sensor rigs becomes a rig problem (``problem.rig``, a
        `jaxcal.ba.RigLayout`: shared frame poses and sensor_from_rig, as COLMAP adjusts it);
        False reads every image as an independent pose.

    Returns:
      BundleProblem: one intrinsic group per COLMAP camera, one pose per registered image
      (sorted by image id), one point per point3D (sorted by id), observations ordered by
      (image, point2D index); COLMAP bookkeeping in ``meta["colmap"]`` (module docstring).

    Raises:
      FormatError: bad files (see `load_reconstruction`) or cameras with mixed models.
    """
    import pycolmap

    from ..model import BundleProblem
    from ..camera import get_model

    if pixel_origin not in ("colmap", "opencv"):
        raise ValueError(f"read_colmap(pixel_origin={pixel_origin!r}) must be 'colmap' or 'opencv'.")
    if isinstance(model_dir, pycolmap.Reconstruction):
        rec, fmt, src = model_dir, None, None
    else:
        rec, fmt = load_reconstruction(model_dir)
        src = str(Path(model_dir).resolve())
    where = src or "<pycolmap.Reconstruction>"

    camera_ids = np.array(sorted(rec.cameras), dtype=np.int64)
    cam_models = [rec.cameras[int(c)].model.name for c in camera_ids]
    present = sorted(set(cam_models))
    if model is None:
        if len(present) > 1:
            target = _most_general(present)
            hint = (f"pass model={target!r} (read_colmap) / --model {target} to convert every camera "
                    f"exactly" if target else "convert the cameras to one model in COLMAP first "
                    "(e.g. colmap model_converter / image_undistorter)")
            counts = {m: cam_models.count(m) for m in present}
            raise FormatError(where, None, f"cameras use {len(present)} camera models {counts}; a "
                              f"jaxcal problem holds one model: {hint}")
        target = present[0]
    elif model == "auto":
        target = _most_general(present)
        if target is None:
            raise FormatError(where, None, f"camera models {present} have no common exact "
                              f"generalisation; convert them to one model first")
    else:
        target = model
    try:
        jmodel = get_model(target)
    except ValueError as e:
        raise FormatError(where, None, f"COLMAP camera model {target} is not available in jaxcal "
                          f"yet: {e}") from None

    intrinsics = []
    sizes = []
    for cid, m in zip(camera_ids, cam_models):
        cam = rec.cameras[int(cid)]
        try:
            p = convert_params(np.asarray(cam.params, dtype=np.float64), m, target)
        except ValueError as e:
            raise FormatError(where, None, f"camera {int(cid)}: {e}") from None
        intrinsics.append(p)
        sizes.append((cam.width, cam.height))
    intrinsics = np.asarray(intrinsics, dtype=np.float64).reshape(len(camera_ids), jmodel.num_params)
    cam_index = {int(c): i for i, c in enumerate(camera_ids)}

    image_ids = np.array(sorted(i for i, im in rec.images.items() if im.has_pose), dtype=np.int64)
    unregistered = sorted(im.name for im in rec.images.values() if not im.has_pose)
    point_ids = np.array(sorted(rec.points3D), dtype=np.int64)
    point_index = {int(p): k for k, p in enumerate(point_ids)}

    n_img = len(image_ids)
    quat = np.zeros((n_img, 4))
    trans = np.zeros((n_img, 3))
    names, image_camera, frame_ids, keypoints = [], np.zeros(n_img, np.int64), [], []
    obs_px, obs_img, obs_pt, obs_idx = [], [], [], []
    for k, iid in enumerate(image_ids):
        im = rec.images[int(iid)]
        cfw = im.cam_from_world()
        x, y, z, w = np.asarray(cfw.rotation.quat, dtype=np.float64)
        quat[k] = (w, x, y, z)
        trans[k] = np.asarray(cfw.translation, dtype=np.float64)
        names.append(im.name)
        image_camera[k] = cam_index[im.camera_id]
        frame_ids.append(im.frame_id)
        pts2d = im.points2D
        xy = np.array([p.xy for p in pts2d], dtype=np.float64).reshape(-1, 2)
        pid = np.array([p.point3D_id for p in pts2d], dtype=np.uint64)
        keypoints.append(xy)
        sel = np.flatnonzero(pid != INVALID_POINT3D_ID)
        obs_px.append(xy[sel])
        obs_img.append(np.full(len(sel), k, np.int64))
        obs_pt.append(np.array([point_index[int(pid[j])] for j in sel], dtype=np.int64))
        obs_idx.append(sel.astype(np.int64))

    points = np.zeros((len(point_ids), 3))
    colors = np.zeros((len(point_ids), 3), np.uint8)
    errors = np.zeros(len(point_ids))
    for k, pid in enumerate(point_ids):
        p = rec.points3D[int(pid)]
        points[k] = p.xyz
        colors[k] = p.color
        errors[k] = p.error

    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
    obs_pixels = cat(obs_px, (0, 2)).astype(np.float64)
    rig_meta = []
    multi_sensor = False
    for rig_id, rig in rec.rigs.items():
        non_ref = [int(s.id) for s in rig.non_ref_sensors]
        multi_sensor |= bool(non_ref)
        rig_meta.append({"rig_id": int(rig_id), "ref_camera": int(rig.ref_sensor_id.id),
                         "other_cameras": non_ref})
    layout = _rig_layout(rec, image_ids) if multi_sensor and rigs else None
    meta = {
        "pixel_origin": pixel_origin,
        "colmap": {
            "model_dir": src, "format": fmt,
            "camera_ids": camera_ids, "image_ids": image_ids, "point3D_ids": point_ids,
            "frame_ids": np.asarray(frame_ids, np.int64),
            "camera_models": tuple(cam_models),
            "colors": colors, "errors": errors,
            "obs_point2D_idx": cat(obs_idx, (0,)).astype(np.int64),
            "keypoints": tuple(keypoints),
            "rigs": rig_meta, "multi_sensor": multi_sensor,
            "rig_frame_ids": None if layout is None else np.asarray(layout[1], np.int64),
            "rig_sensors": None if layout is None else tuple(layout[2]),
            "unregistered_images": tuple(unregistered),
        },
    }
    if pixel_origin == "opencv":
        from ..camera import shift_pixel_origin

        intrinsics = shift_pixel_origin(target, intrinsics, -0.5)
        obs_pixels = obs_pixels - 0.5
    return BundleProblem(
        model=target, intrinsics=intrinsics, image_camera=image_camera, quat_wxyz=quat,
        translation=trans, points=points, obs_pixels=obs_pixels,
        obs_image=cat(obs_img, (0,)).astype(np.int64), obs_point=cat(obs_pt, (0,)).astype(np.int64),
        image_names=tuple(names), camera_sizes=np.asarray(sizes, np.int64).reshape(-1, 2),
        rig=layout[0] if layout else None, meta=meta,
    )


def _rig_layout(rec, image_ids):
    """(RigLayout, frame ids, sensors as (rig id, camera id)) of the registered images: one
    sensor per (rig, camera), reference sensors held at the identity, one frame per frame id.
    The images' poses are re-composed from it (they equal COLMAP's cam_from_world to rounding)."""
    from ..model import RigLayout

    sensors, s_index, frames, f_index = [], {}, [], {}
    img_s, img_f = [], []
    for iid in image_ids:
        im = rec.images[int(iid)]
        fr = im.frame
        key = (int(fr.rig_id), int(im.camera_id))
        if key not in s_index:
            s_index[key] = len(sensors)
            sensors.append(key)
        if int(im.frame_id) not in f_index:
            f_index[int(im.frame_id)] = len(frames)
            frames.append(int(im.frame_id))
        img_s.append(s_index[key])
        img_f.append(f_index[int(im.frame_id)])

    def wxyz(T):
        x, y, z, w = np.asarray(T.rotation.quat, np.float64)
        return (w, x, y, z), np.asarray(T.translation, np.float64)

    sq, st_, ref = [], [], []
    for rig_id, cam_id in sensors:
        rig = rec.rigs[rig_id]
        is_ref = int(rig.ref_sensor_id.id) == cam_id
        ref.append(is_ref)
        if is_ref:
            sq.append((1.0, 0.0, 0.0, 0.0))
            st_.append(np.zeros(3))
        else:
            sid = pycolmap_sensor(rig, cam_id)
            q, t = wxyz(rig.sensor_from_rig(sid))
            sq.append(q)
            st_.append(t)
    fq, ft = [], []
    for fid in frames:
        q, t = wxyz(rec.frames[fid].rig_from_world)
        fq.append(q)
        ft.append(t)
    ref = np.asarray(ref, bool)
    layout = RigLayout(image_sensor=np.asarray(img_s, np.int64), image_frame=np.asarray(img_f, np.int64),
                       sensor_quat_wxyz=np.asarray(sq, np.float64),
                       sensor_translation=np.asarray(st_, np.float64).reshape(-1, 3),
                       sensor_free=~ref, sensor_is_ref=ref,
                       frame_quat_wxyz=np.asarray(fq, np.float64),
                       frame_translation=np.asarray(ft, np.float64).reshape(-1, 3))
    return layout, frames, sensors


def pycolmap_sensor(rig, cam_id):
    """The pycolmap sensor_t of camera `cam_id` among `rig`'s non-reference sensors."""
    for sid in rig.non_ref_sensors:
        if int(sid.id) == int(cam_id):
            return sid
    raise KeyError(cam_id)


# ----------------------------------------------------------------------------- write


def _world_state(problem):
    """Intrinsics in COLMAP's pixel origin, poses and points with `origin` added back."""
    from ..camera import shift_pixel_origin
    from ..geometry import so3

    intr = np.asarray(problem.intrinsics, dtype=np.float64)
    obs = np.asarray(problem.obs_pixels, dtype=np.float64)
    if problem.meta.get("pixel_origin", "colmap") == "opencv":
        intr = shift_pixel_origin(problem.model, intr, 0.5)
        obs = obs + 0.5
    quat = np.asarray(problem.quat_wxyz, dtype=np.float64)
    trans = np.asarray(problem.translation, dtype=np.float64)
    pts = np.asarray(problem.points, dtype=np.float64)
    if problem.origin is not None and np.any(np.asarray(problem.origin) != 0):
        o = np.asarray(problem.origin, dtype=np.float64)
        R = np.asarray(so3.matrix_from_quat(quat))
        trans = trans - R @ o
        pts = pts + o
    return intr, obs, quat, trans, pts


def _rigid(pycolmap, q_wxyz, t):
    w, x, y, z = q_wxyz
    return pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([x, y, z, w])), np.asarray(t, np.float64))


def write_colmap(problem, out_dir, format: str = "bin", reference=None) -> Path:
    """Write `problem` as a COLMAP sparse model that pycolmap and the COLMAP GUI/CLI read.

    Args:
      problem: a BundleProblem (from `read_colmap`, or any problem with image names).
      out_dir: output folder (created); the files are written to a temporary folder first and
        moved in, so a failed write leaves no half model.
      format: "bin" (cameras/images/points3D/rigs/frames.bin) or "txt".
      reference: the model the problem came from (folder or pycolmap.Reconstruction); default
        ``problem.meta["colmap"]["model_dir"]``. With a reference, ids, unobserved keypoints,
        unregistered images, rigs, colours and errors are kept and only intrinsics, poses and
        point positions are replaced (errors are recomputed only if geometry changed), so an
        unadjusted round trip is lossless. Points beyond the reference's (e.g. GCPs) are added.
        Without one, a model with trivial rigs is built from the problem alone.

    Returns the output folder.
    """
    import pycolmap

    if format not in ("bin", "txt"):
        raise ValueError(f"write_colmap(format={format!r}) must be 'bin' or 'txt'.")
    problem.validate()
    meta = problem.meta.get("colmap", {})
    if reference is None and meta.get("model_dir") and Path(meta["model_dir"]).is_dir():
        reference = meta["model_dir"]
    intr, obs, quat, trans, pts = _world_state(problem)
    if reference is not None:
        rec = _update_reference(pycolmap, problem, reference, intr, obs, quat, trans, pts)
    else:
        rec = _build_new(pycolmap, problem, intr, obs, quat, trans, pts)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=".colmap-"))
    try:
        (rec.write_binary if format == "bin" else rec.write_text)(str(tmp))
        for f in sorted(tmp.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _update_reference(pycolmap, problem, reference, intr, obs, quat, trans, pts):
    meta = problem.meta.get("colmap", {})
    if isinstance(reference, pycolmap.Reconstruction):
        rec = pycolmap.Reconstruction(reference)  # copy: never modify the caller's object
    else:
        rec, _ = load_reconstruction(reference)
    camera_ids = meta.get("camera_ids")
    image_ids = meta.get("image_ids")
    point_ids = meta.get("point3D_ids")
    if camera_ids is None or len(camera_ids) != problem.num_cameras or len(image_ids) != problem.num_images:
        raise ValueError("write_colmap(reference=...): the problem's cameras/images do not match the "
                         "reference's (meta['colmap'] ids missing or of another size); pass "
                         "reference=None to build a new model.")
    changed = False
    for c, cid in enumerate(camera_ids):
        cam = rec.cameras[int(cid)]
        if cam.model.name != problem.model:
            cam.model = getattr(pycolmap.CameraModelId, problem.model)
            changed = True
        old = np.asarray(cam.params, dtype=np.float64)
        if old.shape != intr[c].shape or np.any(old != intr[c]):
            cam.params = intr[c]
            changed = True
    if problem.rig is not None:
        return _update_rig(pycolmap, rec, problem, meta, intr, obs, pts, changed, point_ids,
                           image_ids)
    ref_sensor = {r["ref_camera"] for r in meta.get("rigs", [])} or None
    for k, iid in enumerate(image_ids):
        im = rec.images[int(iid)]
        if ref_sensor is not None and im.camera_id not in ref_sensor:
            continue  # non-reference sensor of a rig: its pose follows the frame (module doc)
        cur = im.cam_from_world()
        x, y, z, w = np.asarray(cur.rotation.quat)
        if np.any(np.array([w, x, y, z]) != quat[k]) or np.any(np.asarray(cur.translation) != trans[k]):
            im.frame.rig_from_world = _rigid(pycolmap, quat[k], trans[k])
            changed = True
    return _update_points(pycolmap, rec, problem, obs, pts, changed, point_ids, image_ids)


def _update_rig(pycolmap, rec, problem, meta, intr, obs, pts, changed, point_ids, image_ids):
    """A rig problem's frames (rig_from_world) and non-reference sensors (sensor_from_rig)
    into the reference reconstruction; origin added back on the frames."""
    from ..geometry import so3_np

    rig = problem.rig
    frame_ids, sensors = meta.get("rig_frame_ids"), meta.get("rig_sensors")
    if frame_ids is None or len(frame_ids) != rig.num_frames or len(sensors) != rig.num_sensors:
        raise ValueError("write_colmap: the rig problem's frames/sensors do not match "
                         "meta['colmap'] (rig_frame_ids, rig_sensors); read it with read_colmap.")
    fq = np.asarray(rig.frame_quat_wxyz, np.float64)
    ft = np.asarray(rig.frame_translation, np.float64)
    if problem.origin is not None and np.any(np.asarray(problem.origin) != 0):
        ft = ft - so3_np.matrix_from_quat(fq) @ np.asarray(problem.origin, np.float64)
    for j, fid in enumerate(frame_ids):
        fr = rec.frames[int(fid)]
        cur = fr.rig_from_world
        x, y, z, w = np.asarray(cur.rotation.quat)
        if np.any(np.array([w, x, y, z]) != fq[j]) or np.any(np.asarray(cur.translation) != ft[j]):
            fr.rig_from_world = _rigid(pycolmap, fq[j], ft[j])
            changed = True
    for s, (rig_id, cam_id) in enumerate(sensors):
        if rig.sensor_is_ref[s]:
            continue
        r = rec.rigs[int(rig_id)]
        sid = pycolmap_sensor(r, cam_id)
        cur = r.sensor_from_rig(sid)
        x, y, z, w = np.asarray(cur.rotation.quat)
        q, t = rig.sensor_quat_wxyz[s], rig.sensor_translation[s]
        if np.any(np.array([w, x, y, z]) != q) or np.any(np.asarray(cur.translation) != t):
            r.set_sensor_from_rig(sid, _rigid(pycolmap, q, t))
            changed = True
    return _update_points(pycolmap, rec, problem, obs, pts, changed, point_ids, image_ids)


def _update_points(pycolmap, rec, problem, obs, pts, changed, point_ids, image_ids):
    n_ref = len(point_ids) if point_ids is not None else 0
    for k in range(min(n_ref, problem.num_points)):
        p = rec.points3D[int(point_ids[k])]
        if np.any(np.asarray(p.xyz) != pts[k]):
            p.xyz = pts[k]
            changed = True
    if problem.num_points > n_ref:
        _add_new_points(pycolmap, rec, problem, obs, pts, image_ids, n_ref)
        changed = True
    if changed:
        rec.update_point_3d_errors()
    return rec


def _add_new_points(pycolmap, rec, problem, obs, pts, image_ids, start):
    """Points appended to the problem (e.g. GCPs): new point3D with new keypoints as their track."""
    sel = np.flatnonzero(problem.obs_point >= start)
    tracks: dict[int, list] = {}
    for k in sel:
        iid = int(image_ids[problem.obs_image[k]])
        pts2d = rec.images[iid].points2D  # a reference: append extends the image in place
        pts2d.append(pycolmap.Point2D(obs[k]))
        tracks.setdefault(int(problem.obs_point[k]), []).append(
            pycolmap.TrackElement(iid, len(pts2d) - 1))
    for j in range(start, problem.num_points):
        rec.add_point3D(pts[j], pycolmap.Track(tracks.get(j, [])), np.array([255, 0, 0], np.uint8))


def _build_new(pycolmap, problem, intr, obs, quat, trans, pts):
    meta = problem.meta.get("colmap", {})
    n_cam, n_img, n_pt = problem.num_cameras, problem.num_images, problem.num_points
    camera_ids = meta.get("camera_ids", np.arange(1, n_cam + 1))
    image_ids = meta.get("image_ids", np.arange(1, n_img + 1))
    point_ids = meta.get("point3D_ids")
    if len(camera_ids) != n_cam:
        camera_ids = np.arange(1, n_cam + 1)
    if len(image_ids) != n_img:
        image_ids = np.arange(1, n_img + 1)
    sizes = problem.camera_sizes
    if sizes is None:
        raise ValueError("write_colmap: problem.camera_sizes (width, height per camera) is needed "
                         "to write a COLMAP model.")
    names = problem.image_names or tuple(f"image{i:05d}" for i in range(n_img))
    rec = pycolmap.Reconstruction()
    for c in range(n_cam):
        cam = pycolmap.Camera.create_from_model_name(int(camera_ids[c]), problem.model, 1.0,
                                                     int(sizes[c][0]), int(sizes[c][1]))
        cam.params = intr[c]
        rec.add_camera_with_trivial_rig(cam)
    keypoints = meta.get("keypoints")
    obs_idx = meta.get("obs_point2D_idx")
    use_kp = (keypoints is not None and obs_idx is not None and len(obs_idx) == problem.num_observations
              and len(keypoints) == n_img)
    idx_per_obs = np.zeros(problem.num_observations, np.int64)
    for i in range(n_img):
        sel = np.flatnonzero(problem.obs_image == i)
        if use_kp:
            xy = np.array(keypoints[i], dtype=np.float64, copy=True)
            xy[obs_idx[sel]] = obs[sel]  # keypoints carry the (possibly edited) observations
            idx_per_obs[sel] = obs_idx[sel]
        else:
            xy = obs[sel]
            idx_per_obs[sel] = np.arange(len(sel))
        im = pycolmap.Image(name=names[i], keypoints=xy.reshape(-1, 2), camera_id=int(camera_ids[problem.image_camera[i]]),
                            image_id=int(image_ids[i]))
        rec.add_image_with_trivial_frame(im, _rigid(pycolmap, quat[i], trans[i]))
    colors = meta.get("colors")
    if colors is None or len(colors) != n_pt:
        colors = np.zeros((n_pt, 3), np.uint8)
    order = np.argsort(problem.obs_point, kind="stable")
    bounds = np.searchsorted(problem.obs_point[order], np.arange(n_pt + 1))
    for j in range(n_pt):
        ks = order[bounds[j]:bounds[j + 1]]
        track = pycolmap.Track([pycolmap.TrackElement(int(image_ids[problem.obs_image[k]]), int(idx_per_obs[k]))
                                for k in ks])
        if point_ids is not None and len(point_ids) == n_pt:
            p = pycolmap.Point3D()
            p.xyz = pts[j]
            p.track = track
            p.color = np.asarray(colors[j], np.uint8)
            rec.add_point3D_with_id(int(point_ids[j]), p)
        else:
            rec.add_point3D(pts[j], track, np.asarray(colors[j], np.uint8))
    rec.update_point_3d_errors()  # a rebuilt model gets errors of its own geometry
    return rec
