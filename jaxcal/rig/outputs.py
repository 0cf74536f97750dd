"""Writers for a RigCalibration: rig.json (the Contract), an OpenCV stereo FileStorage YAML
(R, T, E, F and cv2.stereoRectify's R1, R2, P1, P2, Q), ROS camera_info per camera, a
Kalibr camchain YAML, a COLMAP rig_config.json, report.md with the epipolar-error histogram
and the ranging check, and rectified image pairs with horizontal lines.

Pixel origin: OpenCV's (centre of the top-left pixel at (0, 0)) everywhere except
colmap_rig_config.json, whose camera_params use COLMAP's (+0.5 px).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..camera import get_model
from ..io.opencv import opencv_distortion
from .calibrate import RigCalibration, essential, fundamental, rig_dict


def _K(model, params) -> np.ndarray:
    from ..calib.calibrate import pinhole_of

    fx, fy, cx, cy = pinhole_of(model, params)
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def relative_pose(rc: RigCalibration, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) with x_b = R x_a + T (OpenCV's stereo convention for cameras a -> b)."""
    Ra, ta = rc.sensor_from_rig(a)
    Rb, tb = rc.sensor_from_rig(b)
    R = Rb @ Ra.T
    return R, tb - R @ ta


def stereo_rectification(rc: RigCalibration, a: int = 0, b: int = 1, alpha: float = 0.0) -> dict | None:
    """R, T, E, F of the pair (a, b) and cv2.stereoRectify's R1, R2, P1, P2, Q, roi1, roi2
    (CALIB_ZERO_DISPARITY, `alpha`) on the adjusted values; None when the model has no
    OpenCV pinhole distortion equivalent (fisheye: cv2.fisheye.stereoRectify)."""
    import cv2

    s = rc.solution
    da, db = (opencv_distortion(rc.model, s.intrinsics[c]) for c in (a, b))
    if da is None or db is None:
        return None
    K1, K2 = _K(rc.model, s.intrinsics[a]), _K(rc.model, s.intrinsics[b])
    R, T = relative_pose(rc, a, b)
    T = np.asarray(T, np.float64).reshape(3, 1)
    size = tuple(int(x) for x in rc.sizes[a])
    if da[0] == "fisheye":
        R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(K1, da[1], K2, db[1], size, R, T,
                                                      cv2.CALIB_ZERO_DISPARITY)
        roi1 = roi2 = (0, 0, 0, 0)
    else:
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(K1, da[1], K2, db[1], size, R, T,
                                                          flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
    t = T.ravel()
    return dict(K1=K1, D1=da[1], K2=K2, D2=db[1], R=R, T=t, E=essential(R, t),
                F=fundamental(K1, K2, R, t), R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, roi1=roi1, roi2=roi2,
                kind=da[0], size=size)


def opencv_stereo_yaml_text(rc: RigCalibration, a: int = 0, b: int = 1) -> str | None:
    """cv2.FileStorage YAML of the pair: image size, M1, D1, M2, D2 (as OpenCV's stereo_calib
    sample names them), R, T, E, F, R1, R2, P1, P2, Q and the RMS."""
    import cv2

    st = stereo_rectification(rc, a, b)
    if st is None:
        return None
    fs = cv2.FileStorage("stereo.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", int(st["size"][0]))
    fs.write("image_height", int(st["size"][1]))
    fs.write("camera_1", rc.names[a])
    fs.write("camera_2", rc.names[b])
    fs.write("distortion_model", st["kind"])
    for key, val in (("M1", st["K1"]), ("D1", st["D1"].reshape(1, -1)), ("M2", st["K2"]),
                     ("D2", st["D2"].reshape(1, -1)), ("R", st["R"]), ("T", st["T"].reshape(3, 1)),
                     ("E", st["E"]), ("F", st["F"]), ("R1", st["R1"]), ("R2", st["R2"]),
                     ("P1", st["P1"]), ("P2", st["P2"]), ("Q", st["Q"])):
        fs.write(key, np.asarray(val, np.float64))
    fs.write("rms", float(rc.rms_px))
    fs.write("epipolar_rms_px", float(rc.epipolar_rms_px))
    return fs.releaseAndGetString()


def ros_camera_info_text(rc: RigCalibration, c: int, R=None, P=None) -> str | None:
    """ROS sensor_msgs/CameraInfo YAML (camera_calibration_parsers format) of camera c; R, P:
    the rectification and projection of a stereo pair (identity / [K | 0] otherwise)."""
    s = rc.solution
    dist = opencv_distortion(rc.model, s.intrinsics[c])
    if dist is None:
        return None
    kind, D = dist
    dmodel = {"fisheye": "equidistant"}.get(kind, "rational_polynomial" if len(D) == 8 else "plumb_bob")
    K = _K(rc.model, s.intrinsics[c])
    R = np.eye(3) if R is None else R
    P = np.hstack([K, np.zeros((3, 1))]) if P is None else P

    def mat(a, rows, cols):
        vals = ", ".join(f"{x:.12g}" for x in np.asarray(a).ravel())
        return f"\n  rows: {rows}\n  cols: {cols}\n  data: [{vals}]"

    w, h = rc.sizes[c]
    return (f"image_width: {w}\nimage_height: {h}\ncamera_name: {rc.names[c]}\n"
            f"camera_matrix:{mat(K, 3, 3)}\ndistortion_model: {dmodel}\n"
            f"distortion_coefficients:{mat(D, 1, len(D))}\n"
            f"rectification_matrix:{mat(R, 3, 3)}\nprojection_matrix:{mat(P, 3, 4)}\n")


KALIBR = {"OPENCV": ("pinhole", "radtan", ("k1", "k2", "p1", "p2")),
          "OPENCV_FISHEYE": ("pinhole", "equidistant", ("k1", "k2", "k3", "k4")),
          "PINHOLE": ("pinhole", "none", ())}


def kalibr_camchain_text(rc: RigCalibration) -> str | None:
    """Kalibr camchain YAML: per camera camera_model, intrinsics [fu, fv, pu, pv],
    distortion_model/coeffs, resolution, and T_cn_cnm1 (camera n from camera n-1, 4x4) for
    n >= 1. None when the model has no Kalibr equivalent."""
    from ..calib.calibrate import pinhole_of

    if rc.model not in KALIBR:
        return None
    cm, dm, dnames = KALIBR[rc.model]
    m = get_model(rc.model)
    lines = []
    for c, n in enumerate(rc.names):
        p = rc.solution.intrinsics[c]
        lines.append(f"cam{c}:")
        if c:
            R, T = relative_pose(rc, c - 1, c)
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R, T
            lines.append("  T_cn_cnm1:")
            lines += ["  - [" + ", ".join(f"{x:.15g}" for x in row) + "]" for row in M]
            lines.append(f"  cam_overlaps: [{c - 1}]")
        lines.append(f"  camera_model: {cm}")
        lines.append("  intrinsics: [" + ", ".join(f"{x:.15g}" for x in pinhole_of(rc.model, p)) + "]")
        lines.append(f"  distortion_model: {dm}")
        lines.append("  distortion_coeffs: [" + ", ".join(f"{p[m.index(d)]:.15g}" for d in dnames) + "]")
        lines.append(f"  resolution: [{rc.sizes[c][0]}, {rc.sizes[c][1]}]")
        lines.append(f"  rostopic: /{n}/image_raw")
    return "\n".join(lines) + "\n"


def colmap_rig_config(rc: RigCalibration) -> list:
    """COLMAP 4 rig_config.json (`colmap rig_configurator --rig_config_path`): one rig, a
    camera per sensor with image_prefix "<name>/", the reference flagged ref_sensor, the
    others cam_from_rig_rotation (w, x, y, z) / _translation; camera_params in COLMAP's pixel
    origin."""
    import cv2

    from ..camera import shift_pixel_origin
    from ..geometry.so3_np import quat_from_axis_angle

    cams = []
    for c, n in enumerate(rc.names):
        e = {"image_prefix": f"{n}/", "camera_model_name": rc.model,
             "camera_params": shift_pixel_origin(rc.model, rc.solution.intrinsics[c], 0.5).tolist()}
        if c == 0:
            e["ref_sensor"] = True
        else:
            R, t = rc.sensor_from_rig(c)
            q = quat_from_axis_angle(cv2.Rodrigues(R)[0].ravel())
            e["cam_from_rig_rotation"] = np.asarray(q).tolist()
            e["cam_from_rig_translation"] = np.asarray(t).tolist()
        cams.append(e)
    return [{"cameras": cams}]


def plot_epipolar_histogram(rc: RigCalibration, path) -> None:
    """Histogram of the distances (px) of corners from their epipolar lines, per camera."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for c, d in rc.epipolar.items():
        ax.hist(np.asarray(d), bins=40, alpha=0.6, label=f"{rc.names[0]} -> {rc.names[c]}")
    ax.set_xlabel("distance from the epipolar line (px, undistorted)")
    ax.set_ylabel("number of corners")
    ax.set_title(f"Epipolar error (RMS {rc.epipolar_rms_px:.3f} px)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=100)
    plt.close(fig)


def report_markdown(rc: RigCalibration) -> str:
    s = rc.solution
    m = get_model(rc.model)
    lines = [f"# Rig calibration report ({len(rc.names)} cameras, {rc.model})", "",
             f"- joint adjustment: {s.summary.iterations} iterations, {s.summary.termination}; "
             f"RMS {rc.rms_px:.4f} px (sqrt(sum |r|^2 / n corners), both cameras); sigma0 "
             f"{s.sigma0:.4f} px",
             f"- intrinsics {'held at the mono calibrations (CALIB_FIX_INTRINSIC)' if rc.fix_intrinsics is True else 'refined jointly'}",
             f"- frames used for the extrinsics: {len(rc.frames_used)} of {len(rc.frames)}",
             f"- reference camera (rig frame): {rc.names[0]}", "", "## Cameras", "",
             "| camera | size | RMS (px) | " + " | ".join(m.param_names) + " |",
             "|---|---|---|" + "---|" * m.num_params]
    for c, n in enumerate(rc.names):
        lines.append(f"| {n} | {rc.sizes[c][0]}x{rc.sizes[c][1]} | {rc.camera_rms_px[c]:.4f} | "
                     + " | ".join(f"{v:.6g}" for v in s.intrinsics[c]) + " |")
    lines += ["", "## Extrinsics (sensor_from_rig)", "",
              "| camera | translation (m) | sigma t (mm) | rotation vector (deg) | sigma rot (deg) |",
              "|---|---|---|---|---|"]
    import cv2

    for c, n in enumerate(rc.names):
        R, t = rc.sensor_from_rig(c)
        sw, st = s.extrinsic_sigmas(c)
        rv = np.degrees(cv2.Rodrigues(R)[0].ravel())
        lines.append(f"| {n} | {', '.join(f'{x:.6f}' for x in t)} | {', '.join(f'{x * 1e3:.3f}' for x in st)} | "
                     f"{', '.join(f'{x:.4f}' for x in rv)} | {', '.join(f'{x:.4f}' for x in np.degrees(sw))} |")
    lines += ["", f"Baseline {rc.names[0]}-{rc.names[1]}: {rc.baseline_m:.6f} m", "",
              "## Epipolar error", ""]
    for c, d in rc.epipolar.items():
        d = np.asarray(d)
        q = np.percentile(d, [50, 90, 99])
        lines.append(f"- {rc.names[0]} -> {rc.names[c]}: {len(d)} corners, RMS "
                     f"{np.sqrt(np.mean(d * d)):.4f} px, median {q[0]:.4f}, 90 % {q[1]:.4f}, "
                     f"99 % {q[2]:.4f}, max {d.max():.4f} px")
    if rc.epipolar:
        lines += ["", "![epipolar error](epipolar_histogram.png)"]
    lines += ["", "## Ranging check", ""]
    r = rc.ranging
    if r:
        lines.append(f"- board square by triangulation ({r['cameras'][0]}-{r['cameras'][1]}, similarity "
                     f"fit of the board per frame, {r['num_frames']} frames): "
                     f"{r['square_mean_m'] * 1e3:.4f} mm +- {r['square_std_m'] * 1e3:.4f} mm (std over "
                     f"frames) vs {r['square_true_m'] * 1e3:.4f} mm: error {r['error_percent']:+.3f} %")
        lines.append(f"- multi-view consistency: corners triangulated from both cameras vs the board at "
                     f"its adjusted pose: RMS {r['triangulated_vs_board_rms_m'] * 1e3:.3f} mm, max "
                     f"{r['triangulated_vs_board_max_m'] * 1e3:.3f} mm")
    else:
        lines.append("- no corners seen by both of the first two cameras")
    h = rc.holdout
    if h:
        lines += ["", "## Hold-out validation", "",
                  f"- frames {', '.join(str(f) for f in h['frames'])} ({h['num_corners']} corners) were left out of "
                  f"the joint adjustment: epipolar RMS {h['epipolar_rms_px']:.4f} px on them vs "
                  f"{h['epipolar_rms_px_adjusted_frames']:.4f} px on the adjusted frames (ratio "
                  f"{h['epipolar_ratio']:.2f})"]
        r = h.get("ranging") or {}
        if r:
            lines.append(f"- board square by triangulation on the held-out frames ({r['num_frames']} frames): "
                         f"{r['square_mean_m'] * 1e3:.4f} mm vs {r['square_true_m'] * 1e3:.4f} mm: error "
                         f"{r['error_percent']:+.3f} %")
    lines += ["", "## Skipped frames", ""]
    lines += [f"- frame {k['frame']} ({', '.join(k['images'].values()) or 'no images'}): {k['reason']}"
              for k in rc.skipped_frames] or ["- none"]
    return "\n".join(lines) + "\n"


def write_rectified_pairs(rc: RigCalibration, image_paths: dict, out_dir, a: int = 0, b: int = 1,
                          max_pairs: int = 5, line_step_px: int = 40) -> list[Path]:
    """Rectified/<frame>.png: the pair (a, b) rectified side by side with horizontal lines
    (corresponding points lie on the same line when the calibration is right)."""
    import cv2

    st = stereo_rectification(rc, a, b)
    if st is None:
        return []
    size = tuple(int(x) for x in st["size"])
    if st["kind"] == "fisheye":
        maps = [cv2.fisheye.initUndistortRectifyMap(st[f"K{i}"], st[f"D{i}"], st[f"R{i}"], st[f"P{i}"],
                                                    size, cv2.CV_32FC1) for i in (1, 2)]
    else:
        maps = [cv2.initUndistortRectifyMap(st[f"K{i}"], st[f"D{i}"], st[f"R{i}"], st[f"P{i}"], size,
                                            cv2.CV_32FC1) for i in (1, 2)]
    by_name = [{Path(p).name: p for p in image_paths.get(rc.names[c], ())} for c in (a, b)]
    out = Path(out_dir) / "Rectified"
    written = []
    for f in rc.frames_used:
        row = rc.frames[f]
        pa, pb = by_name[0].get(row.get(rc.names[a])), by_name[1].get(row.get(rc.names[b]))
        if pa is None or pb is None:
            continue
        ia, ib = cv2.imread(os.fspath(pa), cv2.IMREAD_COLOR), cv2.imread(os.fspath(pb), cv2.IMREAD_COLOR)
        if ia is None or ib is None:
            continue
        ra = cv2.remap(ia, *maps[0], cv2.INTER_LINEAR)
        rb = cv2.remap(ib, *maps[1], cv2.INTER_LINEAR)
        pair = np.hstack([ra, rb])
        for y in range(line_step_px // 2, pair.shape[0], line_step_px):
            cv2.line(pair, (0, y), (pair.shape[1] - 1, y), (0, 255, 0), 1)
        out.mkdir(parents=True, exist_ok=True)
        ok, buf = cv2.imencode(".png", pair)
        if ok:
            from .._fileio import atomic_write_bytes

            path = out / f"frame{f:03d}.png"
            atomic_write_bytes(path, buf.tobytes())
            written.append(path)
        if len(written) >= max_pairs:
            break
    return written


def write_rig_outputs(rc: RigCalibration, out_dir, image_paths: dict | None = None) -> dict:
    """Everything `jaxcal calibrate-rig` writes into `out_dir`: rig.json, stereo_opencv.yml
    (first two cameras), camera_info_<name>.yaml, camchain.yaml, colmap_rig_config.json,
    report.md, epipolar_histogram.png and, with image paths, Rectified/. Returns {kind: path}."""
    from .._fileio import atomic_write_json, atomic_write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"rig": out / "rig.json"}
    atomic_write_json(files["rig"], rig_dict(rc))
    st = stereo_rectification(rc, 0, 1)
    text = opencv_stereo_yaml_text(rc, 0, 1)
    if text is not None:
        files["opencv_stereo"] = out / "stereo_opencv.yml"
        atomic_write_text(files["opencv_stereo"], text)
    for c, n in enumerate(rc.names):
        R = P = None
        if st is not None and c in (0, 1):
            R, P = st[f"R{c + 1}"], st[f"P{c + 1}"]
        text = ros_camera_info_text(rc, c, R, P)
        if text is not None:
            files[f"ros_{n}"] = out / f"camera_info_{n}.yaml"
            atomic_write_text(files[f"ros_{n}"], text)
    text = kalibr_camchain_text(rc)
    if text is not None:
        files["kalibr"] = out / "camchain.yaml"
        atomic_write_text(files["kalibr"], text)
    files["colmap_rig"] = out / "colmap_rig_config.json"
    atomic_write_json(files["colmap_rig"], colmap_rig_config(rc))
    if rc.epipolar:
        files["epipolar_histogram"] = out / "epipolar_histogram.png"
        plot_epipolar_histogram(rc, files["epipolar_histogram"])
    files["report"] = out / "report.md"
    atomic_write_text(files["report"], report_markdown(rc))
    if image_paths:
        for k, p in enumerate(write_rectified_pairs(rc, image_paths, out)):
            files[f"rectified{k}"] = p
    return files
