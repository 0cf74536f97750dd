"""Self-calibrating bundle adjustment of a simulated UAV block.

What it shows: a camera whose lab values are off (focal length +1 %, principal point at the
image centre, no distortion) is recovered by the adjustment itself. The block (nadir strips
plus cross strips, GCPs at the corners, check points on a grid) is simulated with
`jaxcal.sim`; `jaxcal.ba.solve` refines the OPENCV intrinsics (fx, fy, cx, cy, k1, k2, p1, p2)
together with poses and points. The example prints, per parameter, the truth, the start, the
estimate, its posterior sigma and (estimate - truth) / sigma, the solver's correlation
warnings, and the check-point RMSE, then (without --quick) the same block adjusted with the
wrong intrinsics held fixed, whose check points are much worse.

Run:  python examples/03_self_calibrating_ba.py [--quick]
Prints two tables and one summary line per solve; finishes in well under 30 s on a laptop CPU.
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller block, self-calibration only")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxcal.ba as ba
    from jaxcal.camera import get_model
    from jaxcal.sim.block import BlockDesign, CameraSpec, NoiseSpec, make_problem, simulate_block

    camera = CameraSpec(model="OPENCV", k3=0.0)
    design = BlockDesign(width_m=120.0, length_m=120.0, cross_strips=2, oblique_every=2, camera=camera,
                         num_tie_points=300 if args.quick else 600, seed=3)
    block = simulate_block(design)
    model = get_model(block.model)
    truth = np.asarray(block.intrinsics, dtype=np.float64)
    start = model.initial_params(camera.width_px, camera.height_px, 1.01 * camera.focal_px)
    problem = make_problem(block, NoiseSpec(sigma_px=0.5), seed=1, intrinsics=start)
    print(f"block: {block.summary()}")

    names = model.param_names
    result = ba.solve(problem, refine=ba.Refine(intrinsics=names), gauge=ba.Gauge.controlled(),
                      options=ba.SolveOptions(max_steps=50), throw=False)
    print(f"self-calibration: {result.summary.brief()}")
    rep = result.intrinsics_report[0]
    est, sig = np.asarray(rep["values"]), np.asarray(rep["sigma"])
    print(f"\n{'param':>6} {'truth':>12} {'start':>12} {'estimate':>12} {'sigma':>10} {'(est-truth)/sigma':>18}")
    for i, n in enumerate(rep["names"]):
        j = names.index(n)
        print(f"{n:>6} {truth[j]:12.5f} {start[j]:12.5f} {est[i]:12.5f} {sig[i]:10.2e} {(est[i] - truth[j]) / sig[i]:18.2f}")
    for w in rep["warnings"]:
        print(f"  warning: {w}")
    cp = result.check_points
    print(f"check points: RMSE X {cp['rmse_x']:.4f}  Y {cp['rmse_y']:.4f}  Z {cp['rmse_z']:.4f} m")

    if not args.quick:
        fixed = ba.solve(problem, refine=ba.Refine(intrinsics=()), gauge=ba.Gauge.controlled(),
                         options=ba.SolveOptions(max_steps=50, covariance=False), throw=False)
        cpf = fixed.check_points
        print(f"\nwrong intrinsics held fixed: {fixed.summary.brief()}")
        print(f"check points: RMSE X {cpf['rmse_x']:.4f}  Y {cpf['rmse_y']:.4f}  Z {cpf['rmse_z']:.4f} m "
              f"(self-calibrated: 3-D {cp['rmse_3d']:.4f} m, fixed: {cpf['rmse_3d']:.4f} m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
