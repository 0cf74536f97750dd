"""jaxcal's bundle adjustment checked against COLMAP's own (Ceres) on a COLMAP model.

What it shows: a COLMAP sparse model is read into a jaxcal problem (`jaxcal.io.read_colmap`),
adjusted by pycolmap's Ceres bundle adjuster and by `jaxcal.ba.solve` with the same settings
(COLMAP's default refinement: focal and distortion per camera, poses, points; trivial loss; the
same two images define the gauge), and every comparable quantity is tabulated: costs, RMS,
each camera's intrinsics, Sim3-aligned poses and points, and the intrinsic and pose covariance
against `pycolmap.estimate_ba_covariance` (jaxcal's moved into COLMAP's gauge and rotation
tangent). The adjusted model is written back as a COLMAP model.

Default input: a noisy synthetic OPENCV model from `pycolmap.synthesize_dataset` (2 cameras,
10 images); `--model DIR` takes any COLMAP model, e.g. tests/data/colmap/cup.

Run:  python examples/05_colmap_crosscheck.py [--quick] [--model DIR] [--out DIR]
Prints the cross-check table (name, jaxcal, COLMAP, difference, tolerance, pass) and one
summary line; writes crosscheck.json/.md and model/ to --out. Under 30 s on a laptop CPU.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller synthetic model (6 images)")
    ap.add_argument("--model", default=None, help="COLMAP sparse model folder (default: synthetic)")
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    args = ap.parse_args(argv)

    from jaxcal.runtime.x64 import enable_x64_and_cache

    enable_x64_and_cache()  # float64 + persistent compilation cache (the solve compiles once)
    import pycolmap

    from jaxcal.validate.colmap import crosscheck

    out = Path(args.out or tempfile.mkdtemp(prefix="jaxcal-05-"))
    out.mkdir(parents=True, exist_ok=True)
    model_dir = args.model
    if model_dir is None:
        opts = pycolmap.SyntheticDatasetOptions(
            num_rigs=2, num_cameras_per_rig=1, num_frames_per_rig=3 if args.quick else 5,
            num_points3D=80 if args.quick else 150, camera_model_id=pycolmap.CameraModelId.OPENCV,
            camera_params=[900.0, 910.0, 515.0, 380.0, 0.05, -0.02, 1e-3, -5e-4],
            camera_width=1024, camera_height=768)
        pycolmap.set_random_seed(1)
        rec = pycolmap.synthesize_dataset(opts)
        pycolmap.synthesize_noise(pycolmap.SyntheticNoiseOptions(
            point2D_stddev=0.5, point3D_stddev=0.02, rig_from_world_rotation_stddev=0.2,
            rig_from_world_translation_stddev=0.02), rec)
        model_dir = out / "input"
        model_dir.mkdir(exist_ok=True)
        rec.write_binary(str(model_dir))
    report = crosscheck(model_dir, out, progress=lambda m: None)
    width = max(len(q["name"]) for q in report["quantities"])
    print(f"{'quantity':{width}s}  {'jaxcal':>16s}  {'COLMAP':>16s}  {'difference':>10s}  {'tol':>7s}  pass")
    for q in report["quantities"]:
        j, c, d = (_first(q[k]) for k in ("jaxcal", "colmap", "difference"))
        print(f"{q['name']:{width}s}  {_g(j, '16.10g')}  {_g(c, '16.10g')}  {_g(d, '10.2e')}  "
              f"{q['tolerance']:7.0e}  {'yes' if q['pass'] else 'NO'}")
    info = report["info"]
    print(f"{'ALL PASS' if report['all_pass'] else 'SOME FAIL'}: jaxcal {report['jaxcal_time_s']:.3f} s "
          f"({info['jaxcal_iterations']} it, + {info['jaxcal_compile_time_s']:.1f} s compile), COLMAP "
          f"{report['colmap_time_s']:.3f} s ({info['colmap_iterations']} it); tables and model in {out}")
    return 0 if report["all_pass"] else 1


def _first(v):
    return v[0] if isinstance(v, list) else v  # covariance rows: the first diagonal entry


def _g(v, spec: str) -> str:
    width = int(spec.split(".")[0])
    return f"{'-':>{width}s}" if v is None else format(v, spec)


if __name__ == "__main__":
    sys.exit(main())
