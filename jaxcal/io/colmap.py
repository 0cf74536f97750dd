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
checked (`jaxcal.io.colmap_files`) before pycolmap sees the files so that its C++ errors never
surface without context.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._errors import FormatError

# The file checks and the writer live in their own modules; their public names stay importable
# from here, where the conventions are described.
from .colmap_files import COLMAP_MODEL_NAMES as COLMAP_MODEL_NAMES
from .colmap_files import INVALID_POINT3D_ID as INVALID_POINT3D_ID
from .colmap_files import load_reconstruction as load_reconstruction
from .colmap_files import pycolmap_sensor as pycolmap_sensor
from .colmap_write import write_colmap as write_colmap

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
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    from ..model import BundleProblem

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
    target, jmodel = _target_model(cam_models, model, where)
    intrinsics, sizes = _read_intrinsics(rec, camera_ids, cam_models, target, jmodel.num_params,
                                         where)
    cam_index = {int(c): i for i, c in enumerate(camera_ids)}

    image_ids = np.array(sorted(i for i, im in rec.images.items() if im.has_pose), dtype=np.int64)
    unregistered = sorted(im.name for im in rec.images.values() if not im.has_pose)
    point_ids = np.array(sorted(rec.points3D), dtype=np.int64)
    point_index = {int(p): k for k, p in enumerate(point_ids)}
    quat, trans, names, image_camera, frame_ids, keypoints, obs = _read_images(
        rec, image_ids, cam_index, point_index)
    obs_pixels, obs_image, obs_point, obs_point2d_idx = obs
    points, colors, errors = _read_points(rec, point_ids)

    rig_meta, multi_sensor = _rig_meta(rec)
    layout = _rig_layout(rec, image_ids) if multi_sensor and rigs else None
    meta = {
        "pixel_origin": pixel_origin,
        "colmap": {
            "model_dir": src, "format": fmt,
            "camera_ids": camera_ids, "image_ids": image_ids, "point3D_ids": point_ids,
            "frame_ids": np.asarray(frame_ids, np.int64),
            "camera_models": tuple(cam_models),
            "colors": colors, "errors": errors,
            "obs_point2D_idx": obs_point2d_idx,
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
        obs_image=obs_image, obs_point=obs_point,
        image_names=tuple(names), camera_sizes=np.asarray(sizes, np.int64).reshape(-1, 2),
        rig=layout[0] if layout else None, meta=meta,
    )


def _target_model(cam_models: list[str], model: str | None, where: str):
    """(name, CameraModel) of the jaxcal model every camera is read as (`read_colmap`'s `model`)."""
    from ..camera import get_model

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
    return target, jmodel


def _read_intrinsics(rec, camera_ids, cam_models, target: str, num_params: int, where: str):
    """Intrinsics (n_cam, num_params) in model `target`, COLMAP pixel origin, and the image sizes
    [(width, height)] px, one per camera in `camera_ids` order."""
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
    intrinsics = np.asarray(intrinsics, dtype=np.float64).reshape(len(camera_ids), num_params)
    return intrinsics, sizes


def _cat(xs, shape):
    """np.concatenate(xs), or zeros of `shape` when there is nothing to join."""
    return np.concatenate(xs) if xs else np.zeros(shape)


def _read_images(rec, image_ids, cam_index: dict, point_index: dict):
    """Poses and observations of the registered images `image_ids`, in that order.

    Returns quat_wxyz (n_img, 4) and translation (n_img, 3) of cam_from_world (m), image names,
    camera index (n_img,), frame ids, every image's keypoints (k, 2) px, and the observations
    (pixels (n_obs, 2) px, image index, point index, point2D index), ordered by (image, point2D).
    """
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
    obs = (_cat(obs_px, (0, 2)).astype(np.float64), _cat(obs_img, (0,)).astype(np.int64),
           _cat(obs_pt, (0,)).astype(np.int64), _cat(obs_idx, (0,)).astype(np.int64))
    return quat, trans, names, image_camera, frame_ids, keypoints, obs


def _read_points(rec, point_ids):
    """Positions (n_pt, 3) m, colours (n_pt, 3) uint8 RGB and mean reprojection errors (n_pt,) px
    of the points3D `point_ids`, in that order."""
    points = np.zeros((len(point_ids), 3))
    colors = np.zeros((len(point_ids), 3), np.uint8)
    errors = np.zeros(len(point_ids))
    for k, pid in enumerate(point_ids):
        p = rec.points3D[int(pid)]
        points[k] = p.xyz
        colors[k] = p.color
        errors[k] = p.error
    return points, colors, errors


def _rig_meta(rec):
    """([{rig_id, ref_camera, other_cameras}] per rig, whether any rig has several sensors)."""
    rig_meta = []
    multi_sensor = False
    for rig_id, rig in rec.rigs.items():
        non_ref = [int(s.id) for s in rig.non_ref_sensors]
        multi_sensor |= bool(non_ref)
        rig_meta.append({"rig_id": int(rig_id), "ref_camera": int(rig.ref_sensor_id.id),
                         "other_cameras": non_ref})
    return rig_meta, multi_sensor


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
