"""`jaxcal.ba.BundleProblem` -> COLMAP sparse model (pycolmap 4.x), updating the model the problem
was read from when there is one, so that what jaxcal does not hold (keypoints, colours, rigs)
survives. Conventions in `jaxcal.io.colmap`.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .colmap_files import load_reconstruction, pycolmap_sensor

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
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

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
