"""The CLI's error contract over every command, on bad inputs generated from the valid fixtures
in tests/data (BAL, the COLMAP cup subset, the OpenCV chessboard images, GCPs) and files
written here (calibration.json, scenario TOML, point tables): exit code 2, exactly one stderr
line `jaxcal <command>: error: ...` without a traceback, and --out exactly as before the call
(absent, or an existing folder / file with the same listing and contents). Then: --overwrite
replaces (no stale file survives) for calibrate and adjust.

Calls `jaxcal.cli.main` in-process (argparse errors raise SystemExit(2)); capfd also catches
what C++ libraries (COLMAP, OpenCV) write to the file descriptors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jaxcal.cli import main

DATA = Path(__file__).resolve().parent / "data"
BAL = DATA / "bal" / "synthetic-10.txt"
CUP = DATA / "colmap" / "cup"
BOARD = sorted((DATA / "opencv_chessboard").glob("left*.jpg"))
GCP = DATA / "gcp" / "boruszyn_gcp_list.txt"
SCENARIO = """title = "bad-input fixture"
[defaults]
trials = 1
[defaults.block]
width_m = 60.0
length_m = 60.0
[[scenario]]
name = "nadir"
calibration = "self"
"""


def _calibration(tmp: Path, name: str = "calib.json", model: str = "OPENCV") -> Path:
    from jaxcal.camera import get_model

    m = get_model(model)
    values = {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, "f": 500.0}
    params = {n: values.get(n, 0.0) for n in m.param_names}
    path = tmp / name
    path.write_text(json.dumps({"model": model, "width": 640, "height": 480, "params": params,
                                "sigma": {n: 0.5 if n in values else 1e-3 for n in m.param_names}}))
    return path


def _write(tmp: Path, name: str, text: str | bytes) -> Path:
    path = tmp / name
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


def _junk_images(tmp: Path, n: int = 2) -> Path:
    d = tmp / "junk"
    for i in range(n):
        _write(d, f"j{i}.jpg", "this is not a JPEG\n")
    return d


def _noise_images(tmp: Path) -> Path:
    """Two images with texture but nothing in common: COLMAP registers no pair."""
    import cv2

    d = tmp / "noise"
    d.mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        img = cv2.GaussianBlur((rng.random((240, 320)) * 255).astype(np.uint8), (5, 5), 0)
        cv2.imwrite(str(d / f"n{i}.jpg"), img)
    return d


def _truncated_cup(tmp: Path) -> Path:
    d = tmp / "cup"
    shutil.copytree(CUP, d)
    data = (d / "points3D.bin").read_bytes()
    (d / "points3D.bin").write_bytes(data[: len(data) // 3])
    return d


def _bad_bal(tmp: Path) -> Path:
    lines = BAL.read_text().splitlines()
    lines[3] = "0 1 2.5"
    return _write(tmp, "broken.txt", "\n".join(lines) + "\n")


def _points(tmp: Path, name: str = "pts.csv") -> Path:
    return _write(tmp, name, "x,y,z\n0.1,0.2,1.0\n-0.3,0.1,2.0\n")


def _handeye(tmp: Path, case: str = "ok") -> list[str]:
    """handeye inputs: calib.json (640x480 OPENCV), corners.npz (3 views of a 9 x 6 board,
    image_names a, b, c) and poses.csv broken as `case` says; every case fails before any solve."""
    g = np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2).astype(float)
    obj = np.concatenate([g * 0.025, np.zeros((54, 1))], 1)
    img = np.tile((100 + 40 * g)[None], (3, 1, 1))
    corners = tmp / "corners.npz"
    np.savez(corners, object_points=np.tile(obj[None], (2 if case == "counts" else 3, 1, 1)),
             image_points=img, image_size=np.array([640, 480]), image_names=np.array(["a", "b", "c"]))
    rows = {"mm": ["1,0,0,0,100,200,300", "1,0,0,0,110,200,300", "1,0,0,0,120,200,300"],
            "not_unit": ["1,0,0,0,0.1,0.2,0.3", "0.9,0.1,0,0,0.1,0.2,0.3", "1,0,0,0,0.1,0.2,0.3"]}.get(
        case, ["1,0,0,0,0.1,0.2,0.3", "0.96592583,0,0,0.25881905,0.1,0.2,0.3", "0.8660254,0,0,0.5,0.1,0.2,0.3"])
    header = "image,qw,qx,qy,qz,tx,ty" + ("" if case == "no_tz" else ",tz")
    poses = _write(tmp, "poses.csv", "\n".join([header] + [f"{n},{r}" for n, r in zip("abc", rows)]) + "\n")
    return ["handeye", "--robot-poses", str(poses), "--corners", str(corners), "--calibration", str(_calibration(tmp))]


def _turntable(tmp: Path, angles: str | None = None) -> list[str]:
    """turntable inputs: calib.json, corners.npz (8 views of a 9 x 6 board, v0..v7) and,
    when given, angles.csv with `angles` as its body."""
    g = np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2).astype(float)
    obj = np.concatenate([g * 0.01, np.zeros((54, 1))], 1)
    corners = tmp / "corners.npz"
    np.savez(corners, object_points=np.tile(obj[None], (8, 1, 1)),
             image_points=np.tile((100 + 30 * g)[None], (8, 1, 1)), image_size=np.array([640, 480]),
             image_names=np.array([f"v{i}" for i in range(8)]))
    argv = ["turntable", "--corners", str(corners), "--calibration", str(_calibration(tmp))]
    if angles is not None:
        argv += ["--angles", str(_write(tmp, "angles.csv", "image,angle_deg\n" + angles))]
    return argv


def _rig_dirs(tmp: Path, n_left: int = 3, n_right: int = 3) -> tuple[str, str]:
    """Globs of two camera folders holding copies of the OpenCV chessboard images."""
    for side, n in (("l", n_left), ("r", n_right)):
        (tmp / side).mkdir(exist_ok=True)
        for p in BOARD[:n]:
            shutil.copy(p, tmp / side / p.name)
    return str(tmp / "l" / "*.jpg"), str(tmp / "r" / "*.jpg")


RIG_BOARD = ["--pattern", "chessboard", "--inner-corners", "9x6", "--square", "0.025"]


OPENCV = "500,500,320,240,0,0,0,0"
SWEEP = SCENARIO + '[sweep]\ntrials = 1\n[sweep.axes]\n"noise.sigma_px" = [0.3]\n'

# name -> (command, build(tmp) -> argv without --out, out kind): out kind is "dir" (a new
# folder), "existing" (a non-empty folder, --overwrite passed: the run must still leave it
# alone), "file" (a file --out of project/unproject) or a literal path.
CASES = {
    # ---------------------------------------------------------------- adjust
    "adjust_missing_problem": ("adjust", lambda t: ["adjust", str(t / "nope.txt")], "dir"),
    "adjust_unknown_suffix": ("adjust", lambda t: ["adjust", str(_write(t, "p.csv", "1,2\n"))], "dir"),
    "adjust_malformed_bal": ("adjust", lambda t: ["adjust", str(_bad_bal(t))], "existing"),
    "adjust_empty_bal": ("adjust", lambda t: ["adjust", str(_write(t, "empty.txt", ""))], "dir"),
    "adjust_bal_header_only": ("adjust", lambda t: ["adjust", str(_write(t, "h.txt", "3 4 10\n"))], "dir"),
    "adjust_max_iterations_negative": ("adjust", lambda t: ["adjust", str(BAL), "--max-iterations", "-1"], "dir"),
    "adjust_max_iterations_text": ("adjust", lambda t: ["adjust", str(BAL), "--max-iterations", "many"], "dir"),
    "adjust_loss_scale_negative": ("adjust", lambda t: ["adjust", str(BAL), "--loss-scale", "-1"], "dir"),
    "adjust_loss_scale_nan": ("adjust", lambda t: ["adjust", str(BAL), "--loss-scale", "nan"], "dir"),
    "adjust_unknown_loss": ("adjust", lambda t: ["adjust", str(BAL), "--loss", "tukey"], "dir"),
    "adjust_mode_without_calibration": ("adjust", lambda t: ["adjust", str(BAL), "--calibration-mode", "fixed"], "dir"),
    "adjust_calibration_not_json": ("adjust", lambda t: ["adjust", str(BAL), "--calibration",
                                                          str(_write(t, "c.json", '{"model": ')),
                                                          "--calibration-mode", "fixed"], "existing"),
    "adjust_calibration_model_mismatch": ("adjust", lambda t: ["adjust", str(BAL), "--calibration",
                                                                str(_calibration(t)), "--calibration-mode",
                                                                "prior"], "dir"),
    "adjust_check_without_gcp": ("adjust", lambda t: ["adjust", str(BAL), "--check", "A"], "dir"),
    "adjust_gcp_with_bal": ("adjust", lambda t: ["adjust", str(BAL), "--gcp", str(GCP)], "dir"),
    "adjust_empty_colmap_folder": ("adjust", lambda t: ["adjust", str((t / "model").mkdir() or t / "model")], "dir"),
    "adjust_truncated_colmap": ("adjust", lambda t: ["adjust", str(_truncated_cup(t))], "existing"),
    "adjust_out_is_a_file": ("adjust", lambda t: ["adjust", str(BAL)], "a_file"),
    "adjust_out_not_empty": ("adjust", lambda t: ["adjust", str(BAL)], "not_empty"),
    "adjust_out_under_a_file": ("adjust", lambda t: ["adjust", str(BAL)], "under_file"),
    "adjust_out_in_proc": ("adjust", lambda t: ["adjust", str(BAL)], "/proc/jaxcal-out"),
    "adjust_unknown_option": ("adjust", lambda t: ["adjust", str(BAL), "--iterations", "5"], "dir"),
    "adjust_no_out": ("adjust", lambda t: ["adjust", str(BAL)], None),
    # ---------------------------------------------------------------- calibrate
    "calibrate_no_inner_corners": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3])], "dir"),
    "calibrate_inner_corners_syntax": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]),
                                                                "--inner-corners", "9y6"], "dir"),
    "calibrate_square_zero": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                       "9x6", "--square", "0"], "dir"),
    "calibrate_square_negative": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                           "9x6", "--square", "-0.02"], "dir"),
    "calibrate_glob_matches_nothing": ("calibrate", lambda t: ["calibrate", str(t / "*.png"), "--inner-corners",
                                                                "9x6"], "dir"),
    "calibrate_missing_image": ("calibrate", lambda t: ["calibrate", str(BOARD[0]), str(t / "left99.jpg"),
                                                         "--inner-corners", "9x6"], "dir"),
    "calibrate_folder_without_images": ("calibrate", lambda t: ["calibrate", str(_write(t, "d/readme.txt", "x").parent),
                                                                 "--inner-corners", "9x6"], "dir"),
    "calibrate_only_unreadable_files": ("calibrate", lambda t: ["calibrate", str(_junk_images(t)),
                                                                 "--inner-corners", "9x6"], "existing"),
    "calibrate_pattern_not_found": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:2]), "--inner-corners",
                                                             "11x8"], "existing"),
    "calibrate_too_few_views": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:2]), "--inner-corners",
                                                         "9x6"], "dir"),
    "calibrate_unknown_model": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                         "9x6", "--model", "OPENCVV"], "dir"),
    "calibrate_fix_unknown_parameter": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                                 "9x6", "--fix", "k7"], "dir"),
    "calibrate_sensor_size_syntax": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                              "9x6", "--sensor-size", "6.17mm"], "dir"),
    "calibrate_scale_to_zero": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                         "9x6", "--scale-to", "0x0"], "dir"),
    "calibrate_charuco_without_squares": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--pattern",
                                                                   "charuco"], "dir"),
    "calibrate_charuco_marker_too_big": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--pattern",
                                                                  "charuco", "--squares", "5x7", "--square", "0.03",
                                                                  "--marker", "0.04"], "dir"),
    "calibrate_charuco_unknown_dictionary": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--pattern",
                                                                      "charuco", "--squares", "5x7", "--square",
                                                                      "0.03", "--marker", "0.02", "--dictionary",
                                                                      "DICT_9X9_7"], "dir"),
    "calibrate_holdout_one": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners", "9x6",
                                                       "--holdout", "1"], "dir"),
    "calibrate_unknown_pattern": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--pattern", "grid"], "dir"),
    "calibrate_out_is_a_file": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                         "9x6"], "a_file"),
    "calibrate_out_in_proc": ("calibrate", lambda t: ["calibrate", *map(str, BOARD[:3]), "--inner-corners",
                                                       "9x6"], "/proc/jaxcal-out"),
    # ---------------------------------------------------------------- colmap-check
    "colmap_check_max_iterations_negative": ("colmap-check", lambda t: ["colmap-check", str(CUP),
                                                                         "--max-iterations", "-1"], "dir"),
    "colmap_check_loss_scale_negative": ("colmap-check", lambda t: ["colmap-check", str(CUP), "--loss-scale",
                                                                     "-1"], "existing"),
    "colmap_check_unknown_model_change": ("colmap-check", lambda t: ["colmap-check", str(CUP), "--model-change",
                                                                      "OPENCVV"], "dir"),
    "colmap_check_unknown_model": ("colmap-check", lambda t: ["colmap-check", str(CUP), "--model", "PINHOL"], "dir"),
    "colmap_check_missing_gcp": ("colmap-check", lambda t: ["colmap-check", str(CUP), "--gcp",
                                                             str(t / "gcp.txt")], "dir"),
    "colmap_check_malformed_gcp": ("colmap-check", lambda t: ["colmap-check", str(CUP), "--gcp",
                                                               str(_write(t, "gcp.txt", "EPSG:2180\n1 2 x\n"))],
                                   "existing"),
    "colmap_check_check_without_gcp": ("colmap-check", lambda t: ["colmap-check", str(CUP), "--check", "A"], "dir"),
    "colmap_check_missing_model": ("colmap-check", lambda t: ["colmap-check", str(t / "nope")], "dir"),
    "colmap_check_truncated_model": ("colmap-check", lambda t: ["colmap-check", str(_truncated_cup(t))], "dir"),
    "colmap_check_out_not_empty": ("colmap-check", lambda t: ["colmap-check", str(CUP)], "not_empty"),
    # ---------------------------------------------------------------- simulate
    "simulate_missing_config": ("simulate", lambda t: ["simulate", "--config", str(t / "nope.toml")], "dir"),
    "simulate_invalid_toml": ("simulate", lambda t: ["simulate", "--config", str(_write(t, "s.toml", "title = \n"))],
                              "dir"),
    "simulate_negative_sigma_px": ("simulate", lambda t: ["simulate", "--config", str(_write(
        t, "s.toml", SCENARIO + "[scenario.noise]\nsigma_px = -0.5\n"))], "existing"),
    "simulate_unknown_key": ("simulate", lambda t: ["simulate", "--config", str(_write(
        t, "s.toml", SCENARIO + "flying_height = 3\n"))], "dir"),
    "simulate_no_scenarios": ("simulate", lambda t: ["simulate", "--config", str(_write(t, "s.toml", "title = 'x'\n"))],
                              "dir"),
    "simulate_trials_zero": ("simulate", lambda t: ["simulate", "--config", str(_write(t, "s.toml", SCENARIO)),
                                                     "--trials", "0"], "dir"),
    "simulate_out_is_a_file": ("simulate", lambda t: ["simulate", "--config", str(_write(t, "s.toml", SCENARIO))],
                               "a_file"),
    "simulate_no_config": ("simulate", lambda t: ["simulate"], "dir"),
    # ---------------------------------------------------------------- demo
    "demo_trials_zero": ("demo", lambda t: ["demo", "--quick", "--trials", "0"], "dir"),
    "demo_trials_text": ("demo", lambda t: ["demo", "--trials", "three"], "dir"),
    "demo_out_under_a_file": ("demo", lambda t: ["demo", "--quick"], "under_file"),
    "demo_out_not_empty": ("demo", lambda t: ["demo", "--quick"], "not_empty"),
    # ---------------------------------------------------------------- calib-diff
    "calib_diff_missing_a": ("calib-diff", lambda t: ["calib-diff", str(t / "a.json"), str(_calibration(t, "b.json"))],
                             "dir"),
    "calib_diff_b_not_json": ("calib-diff", lambda t: ["calib-diff", str(_calibration(t, "a.json")),
                                                        str(_write(t, "b.json", "{\n 'model': 1}"))], "existing"),
    "calib_diff_model_mismatch": ("calib-diff", lambda t: ["calib-diff", str(_calibration(t, "a.json")),
                                                            str(_calibration(t, "b.json", "PINHOLE"))], "dir"),
    "calib_diff_out_not_empty": ("calib-diff", lambda t: ["calib-diff", str(_calibration(t, "a.json")),
                                                           str(_calibration(t, "b.json"))], "not_empty"),
    "calib_diff_one_file": ("calib-diff", lambda t: ["calib-diff", str(_calibration(t, "a.json"))], "dir"),
    # ---------------------------------------------------------------- sfm
    "sfm_missing_folder": ("sfm", lambda t: ["sfm", str(t / "nope")], "dir"),
    "sfm_one_image": ("sfm", lambda t: ["sfm", str(_noise_images(t).joinpath("n1.jpg").unlink() or t / "noise")],
                      "dir"),
    "sfm_non_image_jpg": ("sfm", lambda t: ["sfm", str(_junk_images(t))], "existing"),
    "sfm_no_overlap": ("sfm", lambda t: ["sfm", str(_noise_images(t)), "--no-adjust"], "dir"),
    "sfm_mode_without_calibration": ("sfm", lambda t: ["sfm", str(t), "--calibration-mode", "prior"], "dir"),
    "sfm_calibration_not_json": ("sfm", lambda t: ["sfm", str(t), "--calibration", str(_write(t, "c.json", "[")),
                                                    "--calibration-mode", "prior"], "dir"),
    "sfm_unknown_camera_model": ("sfm", lambda t: ["sfm", str(t), "--camera-model", "SIMPLE_RADIALL"], "dir"),
    "sfm_max_size_zero": ("sfm", lambda t: ["sfm", str(t), "--max-size", "0"], "dir"),
    "sfm_check_without_gcp": ("sfm", lambda t: ["sfm", str(t), "--check", "A"], "dir"),
    "sfm_out_in_proc": ("sfm", lambda t: ["sfm", str(_noise_images(t))], "/proc/jaxcal-out"),
    # ---------------------------------------------------------------- project / unproject
    "project_unknown_model": ("project", lambda t: ["project", str(_points(t)), "--model", "OPENCVV", "--params",
                                                    OPENCV], "file"),
    "project_wrong_param_count": ("project", lambda t: ["project", str(_points(t)), "--model", "OPENCV", "--params",
                                                        "500,500"], "file"),
    "project_param_nan": ("project", lambda t: ["project", str(_points(t)), "--model", "OPENCV", "--params",
                                                "500,nan,320,240,0,0,0,0"], "file"),
    "project_params_text": ("project", lambda t: ["project", str(_points(t)), "--model", "OPENCV", "--params",
                                                  "f=500"], "file"),
    "project_garbage_npy": ("project", lambda t: ["project", str(_write(t, "p.npy", b"garbage bytes\n")), "--model",
                                                  "OPENCV", "--params", OPENCV], "file"),
    "project_object_npy": ("project", lambda t: ["project", str(_object_npy(t)), "--model", "OPENCV", "--params",
                                                 OPENCV], "file"),
    "project_missing_input": ("project", lambda t: ["project", str(t / "nope.csv"), "--model", "OPENCV",
                                                    "--params", OPENCV], "file"),
    "project_csv_with_text": ("project", lambda t: ["project", str(_write(t, "p.csv", "x,y,z\n1,2,3\n1,2,three\n")),
                                                    "--model", "OPENCV", "--params", OPENCV], "file"),
    "project_out_exists": ("project", lambda t: ["project", str(_points(t)), "--model", "OPENCV", "--params",
                                                 OPENCV], "file_exists"),
    "project_out_is_a_folder": ("project", lambda t: ["project", str(_points(t)), "--model", "OPENCV", "--params",
                                                      OPENCV], "not_empty"),
    "unproject_wrong_shape_npy": ("unproject", lambda t: ["unproject", str(_npy(t, np.zeros((4, 3)))), "--model",
                                                          "OPENCV", "--params", OPENCV], "file"),
    "unproject_out_folder_missing": ("unproject", lambda t: ["unproject", str(_npy(t, np.zeros((4, 2)))), "--model",
                                                             "OPENCV", "--params", OPENCV], "file_in_missing"),
    # ---------------------------------------------------------------- models
    "models_unknown_option": ("models", lambda t: ["models", "--yaml"], None),
    # ---------------------------------------------------------------- handeye
    "handeye_missing_poses": ("handeye", lambda t: [*_handeye(t)[:2], str(t / "nope.csv"), *_handeye(t)[3:]], "dir"),
    "handeye_poses_no_tz_column": ("handeye", lambda t: _handeye(t, "no_tz"), "dir"),
    "handeye_poses_in_mm": ("handeye", lambda t: _handeye(t, "mm"), "existing"),
    "handeye_rotation_not_orthonormal": ("handeye", lambda t: _handeye(t, "not_unit"), "dir"),
    "handeye_single_axis_degenerate": ("handeye", lambda t: _handeye(t, "one_axis"), "dir"),
    "handeye_corners_counts_disagree": ("handeye", lambda t: _handeye(t, "counts"), "dir"),
    "handeye_robot_sigma_zero": ("handeye", lambda t: [*_handeye(t), "--robot-sigma", "0", "1e-4"], "dir"),
    "handeye_out_not_empty": ("handeye", lambda t: _handeye(t), "not_empty"),
    # ---------------------------------------------------------------- turntable
    "turntable_missing_corners": ("turntable", lambda t: ["turntable", "--corners", str(t / "nope.npz"),
                                                          "--calibration", str(_calibration(t))], "dir"),
    "turntable_angle_not_a_number": ("turntable", lambda t: _turntable(
        t, "".join(f"v{i},{15 * i}\n" for i in range(7)) + "v7,fifteen\n"), "dir"),
    "turntable_angle_row_missing": ("turntable", lambda t: _turntable(
        t, "".join(f"v{i},{15 * i}\n" for i in range(7))), "existing"),
    "turntable_sigma_px_zero": ("turntable", lambda t: [*_turntable(t), "--sigma-px", "0"], "dir"),
    "turntable_out_not_empty": ("turntable", lambda t: _turntable(t), "not_empty"),
    # ---------------------------------------------------------------- literature
    "literature_unknown_finding": ("literature", lambda t: ["literature", "--only", "f9"], "dir"),
    "literature_one_trial": ("literature", lambda t: ["literature", "--trials", "1"], "dir"),
    "literature_scenarios_missing": ("literature", lambda t: ["literature", "--scenarios", str(t)], "existing"),
    "literature_out_not_empty": ("literature", lambda t: ["literature"], "not_empty"),
    # ---------------------------------------------------------------- sweep
    "sweep_unknown_axis": ("sweep", lambda t: ["sweep", str(_write(t, "s.toml", SWEEP.replace("sigma_px", "sigma_pix"))), "--serial"], "dir"),
    "sweep_empty_axes": ("sweep", lambda t: ["sweep", str(_write(t, "s.toml", SCENARIO + "[sweep]\ntrials = 1\n")), "--serial"], "dir"),
    "sweep_bad_axis_value": ("sweep", lambda t: ["sweep", str(_write(t, "s.toml", SWEEP.replace("[0.3]", "[-0.3]"))), "--serial"], "not_empty"),
    "sweep_missing_config": ("sweep", lambda t: ["sweep", str(t / "nope.toml"), "--serial"], "dir"),
    "sweep_workers_zero": ("sweep", lambda t: ["sweep", str(_write(t, "s.toml", SWEEP)), "--workers", "0"], "dir"),
    "sweep_scheduler_dead": ("sweep", lambda t: ["sweep", str(_write(t, "s.toml", SWEEP)), "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"], "dir"),
    "sweep_out_not_a_sweep": ("sweep", lambda t: ["sweep", str(_write(t, "s.toml", SWEEP)), "--serial"], "not_empty"),
    # ---------------------------------------------------------------- target, plan-calibration
    "target_larger_than_page": ("target", lambda t: ["target", "--squares", "30x20", "--square", "25", "--page", "A4"], "svg"),
    "target_marker_not_smaller": ("target", lambda t: ["target", "--pattern", "charuco", "--squares", "5x7", "--square", "20", "--marker", "20"], "svg"),
    "target_unknown_dictionary": ("target", lambda t: ["target", "--pattern", "charuco", "--squares", "5x7", "--square", "20", "--marker", "15", "--dictionary", "DICT_9X9_7"], "svg"),
    "target_not_svg_or_pdf": ("target", lambda t: ["target", "--squares", "10x7", "--square", "25"], "file"),
    "plan_calibration_board_too_big": ("plan-calibration", lambda t: ["plan-calibration", "--camera", "640x480", "--focal-px", "600", "--target", "chessboard:9x6:0.2", "--distance", "0.4:0.8"], "existing"),
    "plan_calibration_distance_reversed": ("plan-calibration", lambda t: ["plan-calibration", "--camera", "640x480", "--focal-px", "600", "--target", "chessboard:9x6:0.025", "--distance", "0.8:0.4"], "dir"),
    "plan_calibration_bad_poses_csv": ("plan-calibration", lambda t: ["plan-calibration", "--camera", "640x480", "--focal-px", "600", "--target", "chessboard:9x6:0.025", "--distance", "0.4:0.8", "--poses", str(_write(t, "p.csv", "label,u_px\na,1\n"))], "dir"),
    # ---------------------------------------------------------------- design
    "design_no_second_grid": ("design", lambda t: ["design", "--config", str(_write(t, "s.toml", SCENARIO)), "--vary", "second_height_m", "--trials", "0"], "dir"),
    "design_unknown_objective": ("design", lambda t: ["design", "--config", str(_write(t, "s.toml", SCENARIO)), "--vary", "height_m", "--objective", "z_rmse", "--trials", "0"], "dir"),
    "design_no_datum": ("design", lambda t: ["design", "--config", str(_write(t, "s.toml", SCENARIO + 'use_gcp = false\n')), "--vary", "height_m", "--trials", "0"], "dir"),
    "design_bounds_reversed": ("design", lambda t: ["design", "--config", str(_write(t, "s.toml", SCENARIO)), "--vary", "height_m", "--bounds", "height_m=90:60"], "existing"),
    "design_out_not_empty": ("design", lambda t: ["design", "--config", str(_write(t, "s.toml", SCENARIO)), "--vary", "height_m"], "not_empty"),
    # ---------------------------------------------------------------- calibrate-rig
    "calibrate_rig_one_camera": ("calibrate-rig", lambda t: ["calibrate-rig", "--camera", "left", _rig_dirs(t)[0], *RIG_BOARD], "dir"),
    "calibrate_rig_empty_glob": ("calibrate-rig", lambda t: ["calibrate-rig", "--camera", "left", _rig_dirs(t)[0], "--camera", "right", str(t / "none" / "*.jpg"), *RIG_BOARD], "dir"),
    "calibrate_rig_duplicate_names": ("calibrate-rig", lambda t: ["calibrate-rig", "--camera", "a", _rig_dirs(t)[0], "--camera", "a", _rig_dirs(t)[1], *RIG_BOARD], "dir"),
    "calibrate_rig_frame_counts_differ": ("calibrate-rig", lambda t: ["calibrate-rig", "--camera", "left", _rig_dirs(t, 3, 2)[0], "--camera", "right", str(t / "r" / "*.jpg"), *RIG_BOARD], "existing"),
    "calibrate_rig_out_not_empty": ("calibrate-rig", lambda t: ["calibrate-rig", "--camera", "left", _rig_dirs(t)[0], "--camera", "right", _rig_dirs(t)[1], *RIG_BOARD], "not_empty"),
}


def _npy(tmp: Path, a: np.ndarray, name: str = "p.npy") -> Path:
    np.save(tmp / name, a)
    return tmp / name


def _object_npy(tmp: Path) -> Path:
    np.save(tmp / "obj.npy", np.array([{"x": 1}, None], dtype=object), allow_pickle=True)
    return tmp / "obj.npy"


def _snapshot(path: Path):
    """None (absent), bytes (a file), or {relative path: bytes or None for folders}."""
    if not path.exists():
        return None
    if path.is_file():
        return path.read_bytes()
    return {str(p.relative_to(path)): (p.read_bytes() if p.is_file() else None) for p in sorted(path.rglob("*"))}


def _out(tmp: Path, kind) -> Path | None:
    if kind is None:
        return None
    if kind.startswith("/"):
        return Path(kind)
    run = tmp / "run"
    run.mkdir()
    out = run / "out"
    if kind in ("existing", "not_empty"):
        _write(out, "old.txt", "the previous result\n")
        _write(out, "sub/old.json", "{}\n")
    elif kind == "a_file":
        _write(run, "out", "a file, not a folder\n")
    elif kind == "under_file":
        _write(run, "plain", "x\n")
        out = run / "plain" / "out"
    elif kind == "file":
        out = run / "out.csv"
    elif kind == "svg":
        out = run / "board.svg"
    elif kind == "file_exists":
        out = _write(run, "out.csv", "u,v,valid\n1,2,1\n")
    elif kind == "file_in_missing":
        out = run / "missing" / "out.npy"
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_exits_2_with_one_line_and_leaves_out_as_it_was(name, tmp_path, capfd):
    command, build, kind = CASES[name]
    argv = build(tmp_path)
    out = _out(tmp_path, kind)
    if out is not None:
        argv += ["--out", str(out)]
        if kind == "existing":
            argv.append("--overwrite")
    before = _snapshot(out) if out is not None else None
    # (not under /proc: its listing is the live process table, which changes on its own)
    around = (sorted(p.name for p in out.parent.iterdir())
              if out is not None and out.parent.is_dir() and out.parent != Path("/proc") else None)
    capfd.readouterr()
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    err = capfd.readouterr().err
    assert rc == 2, (rc, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"jaxcal {command}: error: ") and "Traceback" not in err, err
    if out is not None:
        assert _snapshot(out) == before
        if around is not None:  # no temp folder or probe left beside it
            assert sorted(p.name for p in out.parent.iterdir()) == around


def test_the_corpus_is_large_and_covers_every_command():
    from jaxcal.cli import build_parser

    commands = {c for c, _, _ in CASES.values()}
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert len(CASES) >= 60
    # compare is the block workflow's command, tested with its own fixtures (tests/block)
    assert set(sub.choices) - commands <= {"compare"}, set(sub.choices) - commands


def test_messages_say_what_and_where(tmp_path, capfd):
    """A few messages the issue named, word for word where it matters."""
    def err_of(name):
        _, build, kind = CASES[name]
        (tmp_path / name).mkdir()
        argv = build(tmp_path / name)
        out = _out(tmp_path / name, kind)
        try:
            main(argv + ["--out", str(out)] + (["--overwrite"] if kind == "existing" else []))
        except SystemExit:
            pass
        return capfd.readouterr().err

    assert "s.toml: scenario[0]: noise.sigma_px = -0.5" in err_of("simulate_negative_sigma_px")
    assert "--square must be a positive length in metres" in err_of("calibrate_square_zero")
    assert "matches no file" in err_of("calibrate_glob_matches_nothing")
    assert "j0.jpg: not a readable image" in err_of("sfm_non_image_jpg")
    assert "not a .npy file" in err_of("project_garbage_npy")
    assert "pickled" not in err_of("project_object_npy")
    assert "--max-iterations" in err_of("colmap_check_max_iterations_negative")
    assert "not found in any of the 2 images" in err_of("calibrate_pattern_not_found")
    assert "p.csv:3" in err_of("project_csv_with_text")


def _calibrate(out: Path, images, *extra) -> int:
    return main(["calibrate", *map(str, images), "--inner-corners", "9x6", "--square", "0.025", "--no-images",
                 "--engine", "dense", "--out", str(out), *extra])


@pytest.mark.opencv
def test_calibrate_overwrite_replaces_and_skips_an_unreadable_file(tmp_path, capfd):
    out = tmp_path / "out"
    assert _calibrate(out, BOARD[:6], "--scale-to", "320x240") == 0
    assert (out / "calibration_320x240.json").exists()
    junk = _write(tmp_path, "broken.jpg", "not an image\n")
    capfd.readouterr()
    assert _calibrate(out, [*BOARD[:5], junk], "--overwrite") == 0
    std = capfd.readouterr()
    assert std.err == "" and "warning: broken.jpg: cannot read the image" in std.out
    assert "skipped 1 unreadable file(s): broken.jpg" in std.out
    assert not (out / "calibration_320x240.json").exists()  # replaced, not merged
    per_image = {r["image"]: r for r in json.loads((out / "calibration.json").read_text())["per_image"]}
    assert per_image["broken.jpg"]["used"] is False and "cannot read" in per_image["broken.jpg"]["note"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.jpg", "out"]


def test_adjust_overwrite_replaces_and_honours_the_umask(tmp_path):
    out = tmp_path / "out"
    _write(out, "stale.txt", "from an older run\n")
    _write(out, "adjusted/cameras.txt", "stale\n")
    assert main(["adjust", str(DATA / "bal" / "tiny.txt"), "--out", str(out), "--quiet", "--overwrite",
                 "--max-iterations", "3"]) in (0, 1)
    assert sorted(p.name for p in out.iterdir()) == ["adjusted.txt", "report.json", "summary.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    import os

    umask = os.umask(0)
    os.umask(umask)
    for p in out.iterdir():
        assert p.stat().st_mode & 0o777 == 0o666 & ~umask, p
