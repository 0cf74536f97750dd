"""jaxcal's adjuster against COLMAP's own (Ceres): the cross-check behind `jaxcal colmap-check`.

Both adjust the same input model with the same settings:
* refined: COLMAP's BundleAdjustmentOptions set explicitly to its defaults -- focal length(s)
  and extra (distortion) parameters of every camera, no principal point, all poses and points;
  jaxcal: Refine(intrinsics=focal + extra names of the model).
* loss: the same Ceres loss and scale (cost 0.5 * sum rho(|r|^2), px^2), 1 px a-priori sigma.
* gauge: COLMAP's TWO_CAMS_FROM_WORLD (first image's pose fixed, one translation component of
  the second image fixed); jaxcal's Gauge.first_pose_and_scale on the same two images (which
  fixes the translation component that moves most under scale). Both are minimal, so costs,
  intrinsics and the shape agree; poses and points are compared after a similarity alignment,
  and jaxcal's camera covariance is S-transformed (Baarda) into COLMAP's gauge before comparing.
* convergence: both run to machine precision (Ceres function/gradient/parameter tolerances 0 /
  1e-14 / 0; jaxcal ftol = xtol = 1e-14), so differences measure agreement, not early stops.

Writes DIR/crosscheck.json ({"quantities": [{"name", "jaxcal", "colmap", "difference",
"tolerance", "pass", "note"}], "all_pass", "jaxcal_time_s", "colmap_time_s", "info"}),
DIR/crosscheck.md (the same as a table) and the jaxcal-adjusted model in DIR/model/ (same
format as the input). Optional extras (--gcp, --model-change) adjust again with GCPs/check
points and/or another camera model and write DIR/extras/model/ plus DIR/extras/report.json.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .._fileio import atomic_write_json, atomic_write_text
from .._json import to_json
from ..geometry.similarity import umeyama

# the extras (GCPs, a model change) live in their own module; their names stay importable here
from .colmap_extras import check_options as check_options
from .colmap_extras import extras as extras

TOLERANCES = {
    "cost": 1e-8,  # relative
    "rms": 1e-8,  # relative
    "intrinsics": 1e-6,  # relative
    "rotation_rad": 1e-7,  # absolute angle of R_jaxcal R_colmap^T after alignment
    "position": 1e-6,  # relative to the RMS spread of the projection centres
    "points": 1e-6,  # relative to the RMS spread of the projection centres
    "covariance": 1e-2,  # relative, diagonal entries
}


# ----------------------------------------------------------------------------- COLMAP side


def colmap_gauge_images(rec) -> tuple[int, int, int]:
    """(image_id1, image_id2, fixed translation axis) that COLMAP's TWO_CAMS_FROM_WORLD picks
    for trivial frames (colmap/estimators/bundle_adjustment.cc, FixGaugeWithTwoCamsFromWorld):
    the first registered image by id, then the next one in another frame whose baseline
    (frame1_from_world * frame2_from_world^-1).translation exceeds 1e-9; its largest axis.
    With refined sensor_from_rig only images of a rig's reference sensor qualify."""
    def is_ref(im):
        return int(rec.rigs[im.frame.rig_id].ref_sensor_id.id) == int(im.camera_id)

    ids = sorted(i for i, im in rec.images.items() if im.has_pose and is_ref(im))
    im1 = rec.images[ids[0]]
    T1 = im1.frame.rig_from_world
    for i in ids[1:]:
        im = rec.images[i]
        if im.frame_id == im1.frame_id:
            continue
        b = np.asarray((T1 * im.frame.rig_from_world.inverse()).translation)
        if np.max(np.abs(b)) > 1e-9:
            return ids[0], i, int(np.argmax(np.abs(b)))
    raise ValueError("COLMAP gauge: no second image with a non-zero baseline to the first.")


def colmap_ba_config(rec):
    """pycolmap BundleAdjustmentConfig: every posed image, gauge TWO_CAMS_FROM_WORLD (the
    datum the cross-check compares in)."""
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    cfg = pycolmap.BundleAdjustmentConfig()
    for i in sorted(i for i, im in rec.images.items() if im.has_pose):
        cfg.add_image(i)
    cfg.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    return cfg


def run_colmap(rec, *, loss: str, loss_scale: float, max_steps: int, covariance: bool):
    """pycolmap BA (Ceres) with explicit options; returns (summary, time_s, covariance or None,
    cov_time_s). `rec` is adjusted in place."""
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    o = pycolmap.BundleAdjustmentOptions()
    o.refine_focal_length = True
    o.refine_principal_point = False
    o.refine_extra_params = True
    o.refine_rig_from_world = True
    o.refine_sensor_from_rig = True
    o.refine_points3D = True
    o.print_summary = False
    o.ceres.loss_function_type = getattr(pycolmap.LossFunctionType, loss.upper())
    o.ceres.loss_function_scale = float(loss_scale)
    so = o.ceres.solver_options
    so.function_tolerance = 0.0
    so.gradient_tolerance = 1e-14
    so.parameter_tolerance = 0.0
    so.max_num_iterations = int(max_steps)
    cfg = colmap_ba_config(rec)
    t0 = time.perf_counter()
    adjuster = pycolmap.create_default_ceres_bundle_adjuster(o, cfg, rec)
    summary = adjuster.solve()
    t_solve = time.perf_counter() - t0
    cov, t_cov = None, 0.0
    if covariance:
        t0 = time.perf_counter()
        cov = pycolmap.estimate_ba_covariance(pycolmap.BACovarianceOptions(), rec, adjuster)
        t_cov = time.perf_counter() - t0
    return summary, t_solve, cov, t_cov


# ----------------------------------------------------------------------------- comparison helpers


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), np.finfo(float).tiny)))


def _q(name, jax_val, colmap_val, diff, tol, note=""):
    ok = bool(np.isfinite(diff) and diff <= tol)
    # strict JSON: a difference that could not be computed is null (and fails), never NaN
    return {"name": name, "jaxcal": to_json(jax_val), "colmap": to_json(colmap_val),
            "difference": float(diff) if np.isfinite(diff) else None, "tolerance": float(tol),
            "pass": ok, "note": note}


def _state_from_rec(rec, problem):
    """Intrinsics, quat_wxyz, translation, points of `rec` in `problem`'s order (meta ids)."""
    from ..io.colmap import convert_params

    m = problem.meta["colmap"]
    intr = np.array([convert_params(rec.cameras[int(c)].params, rec.cameras[int(c)].model.name, problem.model)
                     for c in m["camera_ids"]])
    quat, trans = [], []
    for iid in m["image_ids"]:
        T = rec.images[int(iid)].cam_from_world()
        x, y, z, w = np.asarray(T.rotation.quat)
        quat.append((w, x, y, z))
        trans.append(np.asarray(T.translation))
    pts = np.array([rec.points3D[int(p)].xyz for p in m["point3D_ids"]])
    return intr, np.array(quat), np.array(trans), pts


def reprojection_rms(rec) -> tuple[float, float]:
    """(sqrt(mean |r|^2), mean |r|) over all observations, px, computed by pycolmap projection."""
    sq, n, norms = 0.0, 0, 0.0
    for im in rec.images.values():
        if not im.has_pose:
            continue
        pts2d = [p for p in im.points2D if p.has_point3D()]
        if not pts2d:
            continue
        X = np.array([rec.points3D[p.point3D_id].xyz for p in pts2d])
        T = im.cam_from_world()
        pc = X @ np.asarray(T.rotation.matrix()).T + np.asarray(T.translation)
        uv = np.asarray(im.camera.img_from_cam(pc, check_cheirality=False))
        r = uv - np.array([p.xy for p in pts2d])
        d2 = np.sum(r * r, 1)
        sq += float(d2.sum())
        norms += float(np.sqrt(d2).sum())
        n += len(d2)
    return math.sqrt(sq / n), norms / n


def _jaxcal_rms(problem) -> tuple[float, float]:
    from ..camera import img_from_cam
    from ..geometry import so3

    R = np.asarray(so3.matrix_from_quat(problem.quat_wxyz))[problem.obs_image]
    pc = np.einsum("kij,kj->ki", R, problem.points[problem.obs_point]) + problem.translation[problem.obs_image]
    uv, _ = img_from_cam(problem.model, problem.intrinsics[problem.image_camera[problem.obs_image]], pc)
    d2 = np.sum((np.asarray(uv) - problem.obs_pixels) ** 2, 1)
    return float(np.sqrt(d2.mean())), float(np.sqrt(d2).mean())


def _centres(quat, trans):
    from ..geometry import so3

    R = np.asarray(so3.matrix_from_quat(quat))
    return -np.einsum("kji,kj->ki", R, trans), R


def gauge_null_vector(quat, trans, points, image1):
    """Camera-side and point derivatives of a scale change about image1's centre:
    dt_i/ds = t_i + R_i C_1, dX/ds = X - C_1, rotations and intrinsics unchanged."""
    C, R = _centres(np.asarray(quat), np.asarray(trans))
    c1 = C[image1]
    return trans + np.einsum("kij,j->ki", R, c1), points - c1


def s_transform(cov, n, fixed_index):
    """Covariance of a minimally constrained network moved to the gauge that holds parameter
    `fixed_index` (Baarda S-transformation): P = I - n e_f^T / n_f, cov' = P cov P^T."""
    P = np.eye(len(n)) - np.outer(n, np.eye(len(n))[fixed_index]) / n[fixed_index]
    return P @ cov @ P.T


# ----------------------------------------------------------------------------- main entry


def crosscheck(model_dir, out_dir, *, loss="trivial", loss_scale=1.0, max_steps=100, model=None,
               covariance=True, progress=None) -> dict:
    """Run COLMAP's and jaxcal's adjustment on `model_dir`; write crosscheck.json/.md and model/.

    `progress(msg)` receives one line per stage (default: silent). Returns the crosscheck.json
    dict. Raises FormatError/ValueError for bad input.
    """
    from ..runtime.signals import import_pycolmap
    pycolmap = import_pycolmap()

    from .. import ba
    from ..runtime.x64 import require_x64
    from ..camera import get_model
    from ..io.colmap import load_reconstruction, read_colmap, write_colmap

    require_x64()
    progress = progress or (lambda msg: None)
    out = Path(out_dir)
    progress(f"reading {model_dir}")
    rec0, fmt = load_reconstruction(model_dir)
    problem = read_colmap(rec0, model=model)
    problem = problem.replace(meta={**problem.meta, "colmap": {**problem.meta["colmap"],
                                                              "model_dir": str(Path(model_dir).resolve()),
                                                              "format": fmt}})
    jm = get_model(problem.model)
    rig = problem.rig is not None  # multi-sensor rigs: shared frames and sensor_from_rig
    progress(f"{problem.model}: {problem.num_cameras} cameras, {problem.num_images} images, "
             f"{problem.num_points} points, {problem.num_observations} observations"
             + (f"; rigs: {problem.rig.num_frames} frames, {problem.rig.num_sensors} sensors "
                f"({int((~problem.rig.sensor_is_ref).sum())} sensor_from_rig refined)" if rig else ""))

    # --- COLMAP (Ceres)
    id1, id2, axis = colmap_gauge_images(rec0)
    rec_c = pycolmap.Reconstruction(rec0)
    progress("COLMAP bundle adjustment (Ceres) ...")
    summ_c, t_c, cov_c, t_cov_c = run_colmap(rec_c, loss=loss, loss_scale=loss_scale,
                                             max_steps=max_steps, covariance=covariance and not rig)
    cs = summ_c.ceres_summary
    progress(f"COLMAP: {cs.num_successful_steps + cs.num_unsuccessful_steps} iterations, cost "
             f"{cs.initial_cost:.6e} -> {cs.final_cost:.6e}, {t_c:.3f} s ({cs.message})")

    # --- jaxcal
    image_ids = list(problem.meta["colmap"]["image_ids"])
    i1, i2 = image_ids.index(id1), image_ids.index(id2)
    refine = ba.Refine(intrinsics=tuple(jm.focal_names) + tuple(jm.extra_names))
    gauge = ba.Gauge.first_pose_and_scale(i1, i2)
    opts = ba.SolveOptions(loss=loss, loss_scale_px=float(loss_scale), max_steps=int(max_steps),
                           ftol=1e-14, xtol=1e-14, gtol=0.0, covariance=covariance and not rig)
    progress("jaxcal bundle adjustment (compile + solve) ...")
    t0 = time.perf_counter()
    result = ba.solve(problem, refine=refine, gauge=gauge, options=opts, throw=False)
    t_j_total = time.perf_counter() - t0
    sj = result.summary
    t_j = float(sj.solve_time_s)
    progress(f"jaxcal: {sj.iterations} iterations, cost {sj.initial_cost:.6e} -> {sj.final_cost:.6e}, "
             f"{t_j:.3f} s (+ {sj.compile_time_s:.2f} s compile; {sj.termination})")
    adj = result.problem

    # --- comparisons
    qs = _compare_costs(sj, cs, rec_c, adj)
    intr_c, quat_c, trans_c, pts_c = _state_from_rec(rec_c, problem)
    free_cols, q_intr = _compare_intrinsics(problem, adj, intr_c, jm, refine)
    qs += q_intr
    (s, R, t), q_poses = _compare_poses(adj, quat_c, trans_c, pts_c)
    qs += q_poses

    if rig:
        qs += _compare_sensors(problem, adj, rec_c, s)

    info = {"model": problem.model, "num_cameras": problem.num_cameras, "num_images": problem.num_images,
            "num_points": problem.num_points, "num_observations": problem.num_observations,
            "refined_intrinsics": list(refine.intrinsics), "loss": loss, "loss_scale_px": loss_scale,
            "colmap_gauge": {"image_id1": id1, "image_id2": id2, "fixed_translation_axis": axis},
            "jaxcal_iterations": int(sj.iterations), "jaxcal_termination": str(sj.termination),
            "jaxcal_compile_time_s": float(sj.compile_time_s), "jaxcal_wall_time_s": t_j_total,
            "colmap_iterations": int(cs.num_successful_steps + cs.num_unsuccessful_steps),
            "colmap_termination": str(cs.termination_type), "colmap_message": cs.message,
            "colmap_covariance_time_s": t_cov_c, "sim3_scale": s, "pycolmap_version": pycolmap.__version__}
    if rig:
        info["rig"] = {"num_frames": problem.rig.num_frames, "num_sensors": problem.rig.num_sensors,
                       "refined_sensor_from_rig": int((~problem.rig.sensor_is_ref).sum())}
    if covariance and rig:
        info["not_compared"] = {"covariance": (
            "rig model: jaxcal's covariance is over frames and sensor_from_rig, "
            "pycolmap.estimate_ba_covariance's over images; the two are not compared (the "
            "adjustments are).")}
    elif covariance and loss != "trivial":
        info["not_compared"] = {"covariance": (
            f"loss {loss}: Ceres (and so estimate_ba_covariance) linearises the robustified residual "
            f"with Triggs' corrector, jaxcal with the exact Jacobian of sqrt(rho(s)/s) r; the two "
            f"Gauss-Newton covariances differ by construction (they coincide for the trivial loss), "
            f"so the covariance is compared only with --loss trivial.")}
    elif covariance and cov_c is not None:
        qs += _compare_covariance(result, cov_c, problem, adj, rec_c, free_cols, i1, i2, axis, info,
                                  (s, R, t))
    elif covariance:
        qs.append(_q("covariance", None, None, float("nan"), TOLERANCES["covariance"],
                     "pycolmap.estimate_ba_covariance returned None"))

    report = {"model_dir": str(model_dir), "quantities": qs, "all_pass": all(q["pass"] for q in qs),
              "jaxcal_time_s": t_j, "colmap_time_s": t_c, "tolerances": TOLERANCES, "info": info}
    write_colmap(adj, out / "model", fmt, reference=rec0)
    atomic_write_json(out / "crosscheck.json", report)
    atomic_write_text(out / "crosscheck.md", _markdown(report))
    n_fail = sum(not q["pass"] for q in qs)
    progress(f"{len(qs) - n_fail}/{len(qs)} quantities within tolerance -> {out}/crosscheck.md")
    return report


def _compare_costs(sj, cs, rec_c, adj) -> list:
    """Quantities: initial and final cost (jaxcal summary `sj` vs Ceres summary `cs`, px^2) and
    the RMS and mean reprojection errors (px), each from its own final state."""
    qs = []
    qs.append(_q("initial cost (0.5 sum rho, px^2)", sj.initial_cost, cs.initial_cost,
                 _rel(sj.initial_cost, cs.initial_cost), TOLERANCES["cost"],
                 "same input, same cost function: checks the conventions match"))
    qs.append(_q("final cost (0.5 sum rho, px^2)", sj.final_cost, cs.final_cost,
                 _rel(sj.final_cost, cs.final_cost), TOLERANCES["cost"]))
    rms_c, mean_c = reprojection_rms(rec_c)
    rms_j, mean_j = _jaxcal_rms(adj)
    qs.append(_q("RMS reprojection error sqrt(mean |r|^2) (px)", rms_j, rms_c, _rel(rms_j, rms_c),
                 TOLERANCES["rms"], "each from its own final state: jaxcal projection vs pycolmap img_from_cam"))
    qs.append(_q("mean reprojection error mean |r| (px)", mean_j, mean_c, _rel(mean_j, mean_c),
                 TOLERANCES["rms"], "over observations"))
    return qs


def _compare_intrinsics(problem, adj, intr_c, jm, refine):
    """(columns of the refined intrinsics, quantities: each refined intrinsic of each camera,
    relative to max(|value|, 1), and the held ones unchanged)."""
    qs = []
    free_cols = [jm.index(n) for n in refine.intrinsics]
    cam_ids = problem.meta["colmap"]["camera_ids"]
    for c, cid in enumerate(cam_ids):
        for j in free_cols:
            qs.append(_q(f"camera {int(cid)} {jm.param_names[j]}", adj.intrinsics[c, j], intr_c[c, j],
                         abs(adj.intrinsics[c, j] - intr_c[c, j]) / max(abs(intr_c[c, j]), 1.0),
                         TOLERANCES["intrinsics"], "relative (to max(|value|, 1))"))
    fixed_cols = [j for j in range(jm.num_params) if j not in free_cols]
    if fixed_cols:
        d = float(np.max(np.abs(adj.intrinsics[:, fixed_cols] - intr_c[:, fixed_cols])))
        qs.append(_q("fixed intrinsics (principal point) unchanged", 0.0, 0.0, d, 0.0, "bitwise in both"))
    return free_cols, qs


def _compare_poses(adj, quat_c, trans_c, pts_c):
    """((s, R, t) of the Sim3 that takes jaxcal's datum to COLMAP's, quantities: pose rotations
    (rad), projection centres and points after it, relative to the centres' spread)."""
    qs = []
    Cj, Rj = _centres(adj.quat_wxyz, adj.translation)
    Cc, Rc = _centres(quat_c, trans_c)
    s, R, t = umeyama(Cj, Cc)  # colmap ~ s R jaxcal + t
    spread = float(np.sqrt(np.mean(np.sum((Cc - Cc.mean(0)) ** 2, 1))))
    Cj_al = s * Cj @ R.T + t
    Rj_al = Rj @ R.T
    ang = np.array([_angle(Rj_al[i] @ Rc[i].T) for i in range(len(Rc))])
    note = f"after Sim3 alignment jaxcal->COLMAP (scale {s:.12f}); relative to centre spread {spread:.4g}"
    qs.append(_q("pose rotation max angle (rad)", float(ang.max()), 0.0, float(ang.max()),
                 TOLERANCES["rotation_rad"], note))
    dpos = float(np.max(np.linalg.norm(Cj_al - Cc, axis=1)) / spread)
    qs.append(_q("pose centre max difference / spread", dpos, 0.0, dpos, TOLERANCES["position"], note))
    P_al = s * adj.points @ R.T + t
    dpt = np.linalg.norm(P_al - pts_c, axis=1) / spread
    qs.append(_q("points max difference / spread", float(dpt.max()), 0.0, float(dpt.max()),
                 TOLERANCES["points"], note + f"; median {np.median(dpt):.2e}"))
    return (s, R, t), qs


def _compare_sensors(problem, adj, rec_c, scale):
    """sensor_from_rig of every non-reference sensor: rotation angle between the two (rad,
    invariant under the datum) and translation difference relative to its length, jaxcal's
    scaled by the Sim3 scale (the datum's scale)."""
    from ..geometry import so3_np
    from ..io.colmap import pycolmap_sensor

    qs = []
    for s, (rig_id, cam_id) in enumerate(problem.meta["colmap"]["rig_sensors"]):
        if adj.rig.sensor_is_ref[s]:
            continue
        T = rec_c.rigs[int(rig_id)].sensor_from_rig(pycolmap_sensor(rec_c.rigs[int(rig_id)], cam_id))
        Rc = np.asarray(T.rotation.matrix())
        tc = np.asarray(T.translation)
        Rj = so3_np.matrix_from_quat(adj.rig.sensor_quat_wxyz[s:s + 1])[0]
        tj = scale * adj.rig.sensor_translation[s]
        ang = _angle(Rj @ Rc.T)
        qs.append(_q(f"rig {int(rig_id)} camera {int(cam_id)} sensor_from_rig rotation (rad)", ang, 0.0,
                     ang, TOLERANCES["rotation_rad"], "angle between jaxcal's and COLMAP's"))
        d = float(np.linalg.norm(tj - tc) / max(np.linalg.norm(tc), 1e-12))
        qs.append(_q(f"rig {int(rig_id)} camera {int(cam_id)} sensor_from_rig translation", d, 0.0, d,
                     TOLERANCES["position"], "|s t_jaxcal - t_COLMAP| / |t_COLMAP| (s: the Sim3 scale)"))
    return qs


def _angle(R) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))) if np.trace(R) < 2.999999 else \
        float(np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2)


def _compare_covariance(result, cov_c, problem, adj, rec_c, free_cols, i1, i2, axis, info, sim3):
    """Intrinsic and pose covariance diagonals, both in COLMAP's convention: unscaled (J^T J)^-1
    (a-priori sigma 1 px, no sigma0^2 factor), rotation as Ceres' quaternion-manifold tangent
    (left increment of half the angle), order (rotation, t), and COLMAP's gauge (jaxcal's
    S-transformed into it). All pose-covariance rows are compared; the worst one is reported."""
    qs = []
    cc = result.camera_covariance()
    cov_j, scale, pose_slots, intr_slots = _camera_cov_layout(result, cc)
    info["jaxcal_covariance_scale"] = scale
    # 1. map jaxcal's solution and covariance by the alignment X' = s Q X + T onto COLMAP's:
    #    R_i' = R_i Q^T keeps left increments (omega' = omega); t_i' = s t_i - R_i' T, so
    #    dt_i' = s dt_i + [R_i Q^T T]_x domega_i.
    s, Q, T = sim3
    from ..geometry import so3

    Rj = np.asarray(so3.matrix_from_quat(adj.quat_wxyz))
    Rn = Rj @ Q.T
    tn = s * adj.translation - np.einsum("kij,j->ki", Rn, T)
    J = np.eye(cov_j.shape[0])
    for i, sl in pose_slots.items():
        a = Rn[i] @ T
        J[np.ix_(sl[3:6], sl[3:6])] = s * np.eye(3)
        J[np.ix_(sl[3:6], sl[:3])] = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    cov_j = J @ cov_j @ J.T
    # 2. gauge: jaxcal holds t_{i2}[a_j], COLMAP holds t_{i2}[axis]; move jaxcal's to COLMAP's
    #    along the scale null vector at the aligned state.
    if pose_slots.get(i2) is not None:
        dt, _ = gauge_null_vector(so3.quat_from_matrix(Rn), tn, adj.points, i1)
        n = np.zeros(cov_j.shape[0])
        for i, sl in pose_slots.items():
            n[sl[3:6]] = dt[i]
        cov_j = s_transform(cov_j, n, pose_slots[i2][3 + axis])
    # Ceres' (Eigen)QuaternionManifold: q <- [cos|d|, sin|d| d/|d|] * q, i.e. a left increment
    # of angle 2|d|: COLMAP's rotation tangent is d = omega / 2 (jaxcal's omega, R = exp(omega) R0).
    half = np.ones(cov_j.shape[0])
    for sl in pose_slots.values():
        half[sl[:3]] = 0.5
    cov_j = cov_j * np.outer(half, half)
    image_ids = problem.meta["colmap"]["image_ids"]
    cam_ids = problem.meta["colmap"]["camera_ids"]
    worst_i, worst = None, 0.0
    rows = []
    for c, cid in enumerate(cam_ids):
        cam = rec_c.cameras[int(cid)]
        cc_c = cov_c.get_other_params_cov(cam.params)
        if cc_c is None or c not in intr_slots:
            continue
        dj = np.diag(cov_j)[intr_slots[c]] / scale
        dc = np.diag(np.asarray(cc_c))
        if dj.shape != dc.shape:
            continue
        rel = np.abs(dj - dc) / np.abs(dc)
        rows.append((int(cid), dj, dc, rel))
    if rows:
        k = int(np.argmax([r[3].max() for r in rows]))
        cid, dj, dc, rel = rows[k]
        qs.append(_q(f"intrinsic covariance diagonal, worst of {len(rows)} cameras (camera {cid})",
                     dj.tolist(), dc.tolist(), float(rel.max()), TOLERANCES["covariance"],
                     "unscaled (J^T J)^-1, px^2; relative"))
    for i, iid in enumerate(image_ids):
        if i not in pose_slots:
            continue
        cp = cov_c.get_cam_cov_from_world(int(iid))
        if cp is None:
            continue
        cp = np.asarray(cp)
        sl = np.asarray(pose_slots[i])
        keep = np.ones(6, bool)
        if i == i2 and cp.shape[0] == 5:
            keep[3 + axis] = False
        if cp.shape[0] != keep.sum():
            continue
        dj = np.diag(cov_j)[sl[keep]] / scale
        dc = np.diag(cp)
        rel = float(np.max(np.abs(dj - dc) / np.abs(dc)))
        if rel >= worst:
            worst, worst_i = rel, (int(iid), dj, dc)
    if worst_i is not None:
        iid, dj, dc = worst_i
        qs.append(_q(f"pose covariance diagonal (w, t), worst image ({iid})", dj.tolist(), dc.tolist(),
                     worst, TOLERANCES["covariance"], "COLMAP gauge (jaxcal S-transformed), COLMAP's rotation tangent d = omega/2; relative"))
    return qs


def _camera_cov_layout(result, cc):
    """(cov matrix, sigma0^2, {image: 6 slots (w, t)}, {camera: intrinsic slots}) from
    BundleResult.camera_covariance() (labels "image{i}.wx" ... "camera{g}.{param}")."""
    cov = np.asarray(cc["cov"])
    pose_slots, intr_slots = {}, {}
    for k, lab in enumerate(cc["labels"]):
        head, _, _ = lab.partition(".")
        if head.startswith("image"):
            pose_slots.setdefault(int(head[5:]), []).append(k)
        elif head.startswith("camera"):
            intr_slots.setdefault(int(head[6:]), []).append(k)
    s0 = result.summary.sigma0
    return cov, float(s0) ** 2 if s0 else 1.0, pose_slots, intr_slots


def _markdown(report) -> str:
    info = report["info"]
    lines = [
        f"# jaxcal vs COLMAP bundle adjustment: {report['model_dir']}", "",
        f"{info['model']}, {info['num_cameras']} cameras, {info['num_images']} images, "
        f"{info['num_points']} points, {info['num_observations']} observations; refined: "
        f"{', '.join(info['refined_intrinsics'])} per camera, poses, points; loss {info['loss']} "
        f"(scale {info['loss_scale_px']} px).", "",
        f"**{'ALL PASS' if report['all_pass'] else 'SOME FAIL'}**. Time (solve only, same run): "
        f"jaxcal {report['jaxcal_time_s']:.3f} s ({info['jaxcal_iterations']} iterations, + "
        f"{info['jaxcal_compile_time_s']:.2f} s compile), COLMAP {report['colmap_time_s']:.3f} s "
        f"({info['colmap_iterations']} iterations).", "",
        "| quantity | jaxcal | COLMAP | difference | tolerance | pass | note |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for q in report["quantities"]:
        lines.append(f"| {q['name']} | {_fmt(q['jaxcal'])} | {_fmt(q['colmap'])} | {_fmt3(q['difference'])} | "
                     f"{q['tolerance']:.3g} | {'yes' if q['pass'] else '**NO**'} | {q.get('note', '')} |")
    for k, why in info.get("not_compared", {}).items():
        lines += ["", f"Not compared: {k}: {why}"]
    lines += ["", "Conventions: costs are Ceres' 0.5 * sum rho(|r|^2) in px^2 with 1 px a-priori sigma; "
              "covariances are COLMAP's unscaled (J^T J)^-1 (jaxcal's divided by its variance factor), "
              "in COLMAP's gauge; poses and points are compared after a similarity alignment.", ""]
    return "\n".join(lines)


def _fmt3(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.6g}" for x in v[:4]) + (", ...]" if len(v) > 4 else "]")
    if isinstance(v, float):
        return f"{v:.12g}"
    return str(v)
