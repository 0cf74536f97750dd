"""COLMAP benchmark: jaxcal.ba.solve vs pycolmap's Ceres bundle adjuster, same run, same models.

Run:  python -m benchmarks --only colmap [--quick] [--repeats N]

Settings are those of `jaxcal colmap-check` (COLMAP's default refinement: focal + extra
parameters per camera, poses, points; trivial loss; TWO_CAMS_FROM_WORLD gauge vs jaxcal's
first_pose_and_scale on the same images) with a comparable stop: relative cost decrease 1e-6 on
an accepted step (Ceres function_tolerance; jaxcal ftol), at most 100 iterations, covariance off.
Ceres runs with 2 threads and its automatic linear solver choice (DENSE_SCHUR / SPARSE_SCHUR).
jaxcal: a warm-up call times compilation alone; then the minimum of `--repeats` solve times
(`Summary.solve_time_s`, which ends in block_until_ready). Ceres: minimum wall time of
`--repeats` runs on fresh copies. Problems: the real colmap_cup model (77 images; --quick: the
16-image test subset) and a synthetic single-camera SIMPLE_RADIAL block of about 300 images
(--quick: 40) from pycolmap.synthesize_dataset with 0.5 px noise, and a COLMAP 4 rig block (two
3-camera rigs, 50 frames each; --quick: 8) with sensor_from_rig refined by both.
Results: benchmarks/results/colmap-<date>.json and a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
CUP_FULL = Path("/work/shared/data/colmap_cup/sparse/0")
CUP_SUBSET = ROOT / "tests" / "data" / "colmap" / "cup"
FTOL, MAX_ITERATIONS = 1e-6, 100


def synthetic_model(out: Path, num_images: int, num_points: int, seed: int = 3, *, rigs: int = 1,
                    cameras_per_rig: int = 1) -> Path:
    """pycolmap.synthesize_dataset, SIMPLE_RADIAL 1920 x 1080, 0.5 px noise: `rigs` rigs of
    `cameras_per_rig` cameras, num_images frames each (COLMAP 4 rigs/frames)."""
    import pycolmap

    opts = pycolmap.SyntheticDatasetOptions(
        num_rigs=rigs, num_cameras_per_rig=cameras_per_rig, num_frames_per_rig=num_images,
        num_points3D=num_points, track_length=8, camera_model_id=pycolmap.CameraModelId.SIMPLE_RADIAL,
        camera_params=[1200.0, 960.0, 540.0, 0.03], camera_width=1920, camera_height=1080)
    pycolmap.set_random_seed(seed)
    rec = pycolmap.synthesize_dataset(opts)
    pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(
        point2D_stddev=0.5, point3D_stddev=0.01, rig_from_world_rotation_stddev=0.1,
        rig_from_world_translation_stddev=0.01), rec)
    out.mkdir(parents=True, exist_ok=True)
    rec.write_binary(str(out))
    return out


def synthetic_rig_model(out: Path, num_frames: int, num_points: int, seed: int = 4) -> Path:
    """Two 3-camera rigs, num_frames frames each: sensor_from_rig refined by both adjusters
    (the rig path, m = 12 + k camera-side columns per observation)."""
    return synthetic_model(out, num_frames, num_points, seed, rigs=2, cameras_per_rig=3)


def run_ceres(model_dir: Path, repeats: int) -> dict:
    import pycolmap

    from jaxcal.validate.colmap import colmap_ba_config

    runs = []
    for _ in range(repeats):
        rec = pycolmap.Reconstruction(str(model_dir))
        o = pycolmap.BundleAdjustmentOptions()
        o.refine_focal_length, o.refine_principal_point, o.refine_extra_params = True, False, True
        o.refine_rig_from_world = o.refine_sensor_from_rig = True
        o.print_summary = False
        so = o.ceres.solver_options
        so.function_tolerance, so.gradient_tolerance, so.parameter_tolerance = FTOL, 1e-10, 1e-8
        so.max_num_iterations = MAX_ITERATIONS
        so.num_threads = 2
        cfg = colmap_ba_config(rec)
        t0 = time.perf_counter()
        adjuster = pycolmap.create_default_ceres_bundle_adjuster(o, cfg, rec)
        cs = adjuster.solve().ceres_summary
        runs.append({"solve_s": time.perf_counter() - t0,
                     "iterations": int(cs.num_successful_steps + cs.num_unsuccessful_steps),
                     "initial_cost": float(cs.initial_cost), "final_cost": float(cs.final_cost),
                     "termination": str(cs.termination_type).split(".")[-1].lower(),
                     "linear_solver": str(cs.linear_solver_type_used).split(".")[-1]})
    return {**min(runs, key=lambda r: r["solve_s"]), "runs": runs}


def run_jaxcal(model_dir: Path, repeats: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import pycolmap

    import jaxcal.ba as ba
    from jaxcal.camera import get_model
    from jaxcal.validate.colmap import colmap_gauge_images
    from jaxcal.io.colmap import read_colmap

    rec = pycolmap.Reconstruction(str(model_dir))
    problem = read_colmap(rec)
    ids = list(problem.meta["colmap"]["image_ids"])
    id1, id2, _ = colmap_gauge_images(rec)
    m = get_model(problem.model)
    kw = dict(refine=ba.Refine(intrinsics=tuple(m.focal_names) + tuple(m.extra_names)),
              gauge=ba.Gauge.first_pose_and_scale(ids.index(id1), ids.index(id2)),
              options=ba.SolveOptions(loss="trivial", max_steps=MAX_ITERATIONS, ftol=FTOL, covariance=False),
              throw=False)
    t0 = time.perf_counter()
    warm = ba.solve(problem, **kw)
    warm_wall = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        s = ba.solve(problem, **kw).summary
        runs.append({"solve_s": float(s.solve_time_s), "compile_s": float(s.compile_time_s),
                     "iterations": int(s.iterations), "initial_cost": float(s.initial_cost),
                     "final_cost": float(s.final_cost), "termination": str(s.termination),
                     "linear_solver": s.linear_solver})
    best = min(runs, key=lambda r: r["solve_s"])
    return {**best, "compile_s": float(warm.summary.compile_time_s), "warmup_wall_s": warm_wall,
            "runs": runs, "device": str(jax.devices()[0]), "jax": jax.__version__,
            "sizes": {"n_cam": problem.num_cameras, "n_img": problem.num_images,
                      "n_pt": problem.num_points, "n_obs": problem.num_observations}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks --only colmap")
    ap.add_argument("--quick", action="store_true", help="16-image cup subset + 40-image synthetic")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None, help="results JSON (default benchmarks/results/colmap-<date>.json)")
    args, _ = ap.parse_known_args(argv)
    import pycolmap

    tmp = Path(tempfile.mkdtemp(prefix="jaxcal-bench-colmap-"))
    n_syn = 40 if args.quick else 300
    problems = {
        ("cup16" if args.quick or not CUP_FULL.is_dir() else "cup77"):
            CUP_SUBSET if args.quick or not CUP_FULL.is_dir() else CUP_FULL,
        f"synthetic{n_syn}": synthetic_model(tmp / "syn", n_syn, 25 * n_syn),
    }
    n_fr = 8 if args.quick else 50
    problems[f"rig2x3x{n_fr}"] = synthetic_rig_model(tmp / "rig", n_fr, 25 * 6 * n_fr // 2)
    rows = []
    for name, path in problems.items():
        print(f"[bench colmap] {name}: ceres ...", file=sys.stderr, flush=True)
        c = run_ceres(path, args.repeats)
        print(f"[bench colmap] {name}: jaxcal ...", file=sys.stderr, flush=True)
        j = run_jaxcal(path, args.repeats)
        rows.append({"problem": name, "path": str(path), "sizes": j["sizes"], "ceres": c, "jaxcal": j,
                     "time_ratio_jaxcal_over_ceres": j["solve_s"] / c["solve_s"],
                     "final_cost_rel_diff": abs(j["final_cost"] - c["final_cost"]) / c["final_cost"]})
    res = {"benchmark": "colmap", "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "machine": platform.platform(), "pycolmap": pycolmap.__version__, "dtype": "float64",
           "ftol": FTOL, "max_iterations": MAX_ITERATIONS, "repeats": args.repeats, "quick": args.quick,
           "metrics": {"solve_s": {"unit": "s", "better": "lower", "tolerance": 0.25},
                       "time_ratio_jaxcal_over_ceres": {"unit": "1", "better": "lower", "tolerance": 0.25}},
           "results": rows}
    out = Path(args.out) if args.out else RESULTS / f"colmap-{datetime.date.today().isoformat()}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print("| problem | images | points | obs | Ceres s (iters) | jaxcal s (iters) | compile s | ratio | cost rel diff |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        s = r["sizes"]
        print(f"| {r['problem']} | {s['n_img']} | {s['n_pt']} | {s['n_obs']} | {r['ceres']['solve_s']:.3f} "
              f"({r['ceres']['iterations']}) | {r['jaxcal']['solve_s']:.3f} ({r['jaxcal']['iterations']}) | "
              f"{r['jaxcal']['compile_s']:.1f} | {r['time_ratio_jaxcal_over_ceres']:.2f} | "
              f"{r['final_cost_rel_diff']:.1e} |")
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
