"""`jaxcal turntable` outputs: read the inputs (corners file, calibration.json, angles.csv),
run `calibrate_axis`, write DIR/axis.json, DIR/report.md and DIR/turntable.png."""

from __future__ import annotations

import csv
import dataclasses
import os
from pathlib import Path

import numpy as np

from ..io import FormatError
from .adjust import AxisResult, calibrate_axis


def read_angles(path: str | os.PathLike, names: list[str]) -> np.ndarray:
    """Encoder angles (deg) of the positions `names` from a CSV with columns image,angle_deg
    (one row per image; extra images are ignored). Raises FormatError (file, line)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "angles file not found")
    got: dict[str, tuple[float, int]] = {}
    with path.open(newline="") as f:
        rows = csv.reader(f)
        header = next(rows, None)
        if header is None or [h.strip() for h in header[:2]] != ["image", "angle_deg"]:
            raise FormatError(path, 1, "expected the header image,angle_deg",
                              token=",".join(header or []))
        for line, row in enumerate(rows, start=2):
            if not row or not "".join(row).strip():
                continue
            if len(row) < 2:
                raise FormatError(path, line, "expected 2 columns (image, angle_deg)", token=",".join(row))
            name = row[0].strip()
            try:
                a = float(row[1])
            except ValueError:
                raise FormatError(path, line, "angle_deg is not a number", token=row[1]) from None
            if not np.isfinite(a):
                raise FormatError(path, line, "angle_deg must be finite", token=row[1])
            if name in got:
                raise FormatError(path, line, f"image {name!r} appears twice (first on line "
                                              f"{got[name][1]})")
            got[name] = (a, line)
    missing = [n for n in names if n not in got]
    if missing:
        raise FormatError(path, None, f"no angle for {len(missing)} image(s) of the corners file, "
                                      f"e.g. {missing[0]!r}; give one row per image",
                          token=", ".join(missing[:3]))
    return np.array([got[n][0] for n in names])


def check_same_board(views, path) -> None:
    """Every view must hold the same board: a point id has one board position (FormatError
    naming the view and the point)."""
    ref: dict[int, np.ndarray] = {}
    for i, v in enumerate(views):
        for pid, p in zip(np.asarray(v.point_ids), np.asarray(v.object_points, np.float64)):
            q = ref.setdefault(int(pid), p)
            if np.max(np.abs(q - p)) > 1e-9 * max(1.0, float(np.max(np.abs(q)))):
                raise FormatError(path, None, f"view {i} ({v.image}): object point {int(pid)} is "
                                              f"{p.tolist()} but {q.tolist()} in an earlier view; a "
                                              f"turntable session shows one board")


def plot_turntable(result: AxisResult, path) -> None:
    """Per-position reprojection RMS and angle residuals (vs the encoder, or vs the PnP angles
    of the baseline without encoder angles)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), dpi=100)
    k = np.arange(len(result.names))
    a1.bar(k, result.rms_px_per_position, color="tab:blue")
    a1.set_xticks(k, result.names, rotation=60, fontsize=7)
    a1.set_xlabel("position")
    a1.set_ylabel("reprojection RMS per corner (px)")
    a1.set_title(f"reprojection RMS (all: {result.rms_px:.3f} px)")
    if result.encoder_deg is not None:
        ref, what = result.encoder_deg, "encoder"
    else:
        ref, what = result.baseline.angle_deg, "PnP (baseline)"
    res = (result.angle_deg - ref + 180.0) % 360.0 - 180.0
    a2.errorbar(ref, res * 3600.0, yerr=result.sigma_angle_deg * 3600.0, fmt="o", capsize=3)
    a2.axhline(0.0, color="0.5", lw=0.8)
    a2.set_xlabel(f"{what} angle (deg)")
    a2.set_ylabel(f"adjusted - {what} angle (arcsec)")
    a2.set_title("stage angles (error bars: posterior 1 sigma)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def report_markdown(result: AxisResult, inputs: dict) -> str:
    b = result.baseline
    d = result.direction
    lines = [
        "# Rotation-axis calibration (jaxcal turntable)", "",
        f"Inputs: corners `{inputs['corners']}`, calibration `{inputs['calibration']}`, angles "
        f"`{inputs.get('angles') or 'none (unknowns)'}`; {len(result.names)} positions.", "",
        "Camera frame (x right, y down, z along the optical axis), m. The board pose at position k "
        "is inv(A) Rz(theta_k) A cam_from_board_0 (A = axis_from_camera), adjusted as one bundle "
        "adjustment of every corner.", "",
        "| | adjusted | circle fit + PCA (baseline) |", "| --- | --- | --- |",
        f"| direction | {d[0]:.6f}, {d[1]:.6f}, {d[2]:.6f} | "
        f"{b.direction[0]:.6f}, {b.direction[1]:.6f}, {b.direction[2]:.6f} |",
        f"| point (m) | {result.point_m[0]:.6f}, {result.point_m[1]:.6f}, {result.point_m[2]:.6f} | "
        f"{b.point_m[0]:.6f}, {b.point_m[1]:.6f}, {b.point_m[2]:.6f} |",
        f"| angle to the optical axis (deg) | {result.angle_to_optical_axis_deg:.5f} | "
        f"{float(np.degrees(np.arccos(min(1.0, abs(b.direction[2]))))):.5f} |", "",
        f"Posterior sigma (a posteriori, sigma0 = {result.sigma0:.3f}): direction "
        f"{result.sigma_direction_deg:.5f} deg, point {', '.join(f'{x:.2e}' for x in result.sigma_point_m)} m.",
        f"Angle between the adjusted and the baseline axis: {result.baseline_angle_to_adjusted_deg:.5f} deg.",
        f"Reprojection RMS {result.rms_px:.4f} px per corner, all positions. Solver: "
        f"{result.summary.iterations} LM steps, cost {result.summary.initial_cost:.6e} -> "
        f"{result.summary.final_cost:.6e}, {result.summary.termination}.", "",
        "| position | angle (deg) | sigma (deg) | encoder residual (deg) | RMS (px) |",
        "| --- | --- | --- | --- | --- |",
    ]
    enc = result.encoder_residual_deg
    for j, n in enumerate(result.names):
        e = "-" if enc is None else f"{enc[j]:+.5f}"
        lines.append(f"| {n} | {result.angle_deg[j]:.5f} | {result.sigma_angle_deg[j]:.5f} | {e} | "
                     f"{result.rms_px_per_position[j]:.4f} |")
    m = result.mounted
    if m:
        b2 = m["baseline_circle_pca"]
        lines += ["", "## The axis in the mounted camera's frame (Niu et al.'s set-up)", "",
                  "The large board seen by both cameras at position 0 ties the mounted camera to the "
                  "watching one (mounted_from_watcher adjusted jointly with the axis).", "",
                  f"- direction {', '.join(f'{x:.6f}' for x in m['direction'])} (sigma "
                  f"{m['sigma_direction_deg']:.5f} deg), point {', '.join(f'{x:.6f}' for x in m['point_m'])} m",
                  f"- angle to the mounted camera's optical axis: {m['angle_to_optical_axis_deg']:.5f} deg "
                  f"+- {m['sigma_angle_to_optical_axis_deg']:.5f} deg",
                  f"- circle fit + PCA carried over by the two PnP poses: {b2['angle_to_optical_axis_deg']:.5f} deg "
                  f"to the optical axis, {b2['angle_to_adjusted_deg']:.5f} deg from the adjusted axis"]
    if result.warnings:
        lines += ["", "Warnings:", ""] + [f"- {w}" for w in result.warnings]
    return "\n".join(lines) + "\n"


def read_bridge(bridge) -> tuple | None:
    """(watcher_large, mounted_large, mounted calibration dict) from (corners file of the
    watching camera: one view of the large board at position 0; corners file of the mounted
    camera: one view (position 0) or one per position, named as the positions by its
    image_names; the mounted camera's calibration.json)."""
    if bridge is None:
        return None
    from ..calib.corners_io import read_corners
    from ..io.calibration import load_calibration

    wpath, mpath, cpath = bridge
    cw = read_corners(wpath)
    if len(cw.views) != 1:
        raise ValueError(f"{wpath}: the watching camera's large board at position 0 must be one view, "
                         f"found {len(cw.views)}.")
    cm = read_corners(mpath)
    if len(cm.views) == 1:
        mounted = cm.views[0]  # position 0
    else:  # one view per position, named as the positions (image_names)
        mounted = [dataclasses.replace(v, image=n) for v, n in zip(cm.views, cm.image_names)]
    return cw.views[0], mounted, load_calibration(cpath)


def write_turntable(out_dir, corners, calibration, angles=None, *, angle_sigma_deg=0.01,
                    sigma_px=0.2, refine_intrinsics=False, min_span_deg=30.0, bridge=None) -> AxisResult:
    """Read the inputs, calibrate the axis and write axis.json, report.md, turntable.png into
    `out_dir` (an existing folder). Raises ValueError (FormatError) naming the bad input."""
    from .._fileio import atomic_write_json, atomic_write_text
    from ..calib.corners_io import read_corners
    from ..io.calibration import load_calibration

    cs = read_corners(corners)
    check_same_board(cs.views, cs.path)
    calib = load_calibration(calibration)
    names = cs.image_names
    enc = read_angles(angles, names) if angles is not None else None
    result = calibrate_axis(cs.views, calib, enc, angle_sigma_deg=angle_sigma_deg,
                            sigma_px=sigma_px, refine_intrinsics=refine_intrinsics,
                            min_span_deg=min_span_deg, image_size=(cs.width, cs.height),
                            names=names, bridge=read_bridge(bridge))
    out = Path(out_dir)
    d = result.to_json()
    d["inputs"] = {"corners": str(corners), "calibration": str(calibration),
                   "angles": None if angles is None else str(angles),
                   "angle_sigma_deg": angle_sigma_deg if angles is not None else None,
                   "sigma_px": sigma_px, "refine_intrinsics": refine_intrinsics,
                   "bridge": None if bridge is None else [str(x) for x in bridge]}
    atomic_write_json(out / "axis.json", d)
    atomic_write_text(out / "report.md", report_markdown(result, d["inputs"]))
    plot_turntable(result, out / "turntable.png")
    return result
