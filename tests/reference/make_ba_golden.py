"""Record golden bundle-adjustment results (final cost, parameters, sigma0, intrinsic sigmas)
of small test problems, through the public `jaxcal.ba.solve` only.

Written once with the BA core before its v2 refactor (issue 10, item 7: "before the refactor,
record golden results ... after it, results agree to 1e-9 relative"); tests/ba/test_golden.py
re-solves every case with the current core and compares. Run from the repository root:

    python -m tests.reference.make_ba_golden        # writes tests/reference/ba_golden.json
"""

from __future__ import annotations

import datetime
import json
import subprocess
from pathlib import Path

import numpy as np

OUT = Path(__file__).with_name("ba_golden.json")


def cases():
    """name -> (problem, refine, gauge, options): every solver path the core has."""
    import jaxcal.ba as ba
    from tests.ba.synth import make_block

    _, gcp = make_block(seed=1, n_img=8, n_pt=60, noise_px=0.5, n_gcp=6, n_check=4)
    _, free = make_block(seed=2, n_img=8, n_pt=60, noise_px=0.5)
    _, bal = make_block(seed=4, n_img=6, n_pt=50, noise_px=0.5, model="BAL")
    rng = np.random.default_rng(7)
    # 10 % gross outliers for the robust losses and outlier rejection
    out = free.obs_pixels.copy()
    bad = rng.choice(len(out), len(out) // 10, replace=False)
    out[bad] += rng.uniform(-40, 40, (len(bad), 2))
    outl = free.replace(obs_pixels=out)
    # camera-position priors (2 cm) and an intrinsic prior (f +- 5 px, cx, cy +- 3 px)
    from scipy.spatial.transform import Rotation
    q = free.quat_wxyz
    R = Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], 1)).as_matrix()
    centres = -np.einsum("nji,nj->ni", R, free.translation)
    pos = free.replace(position_prior_xyz=centres + 0.02 * rng.standard_normal(centres.shape),
                       position_prior_sigma=np.full(centres.shape, 0.02),
                       intrinsic_prior_mean=free.intrinsics.copy(),
                       intrinsic_prior_cov=np.diag([25.0, 9.0, 9.0, 1e-2, 1e-2])[None])
    # two intrinsic groups (images 0-3, 4-7)
    two = free.replace(intrinsics=np.repeat(free.intrinsics, 2, 0),
                       image_camera=(np.arange(8) >= 4).astype(int))
    opt = ba.SolveOptions
    return {
        "gcp_lm_cholesky": (gcp, ba.Refine(), ba.Gauge.controlled(), opt()),
        "gcp_lm_pcg": (gcp, ba.Refine(), ba.Gauge.controlled(), opt(linear_solver="pcg")),
        "gcp_gn": (gcp, ba.Refine(), ba.Gauge.controlled(), opt(method="gn")),
        "first_pose": (free, ba.Refine(), ba.Gauge.first_pose_and_scale(), opt()),
        "inner": (free, ba.Refine(), ba.Gauge.inner(), opt()),
        "bal_free": (bal, ba.Refine(), ba.Gauge.free(), opt()),
        "cauchy": (outl, ba.Refine(), ba.Gauge.first_pose_and_scale(),
                   opt(loss="cauchy", loss_scale_px=2.0)),
        "huber_pcg": (outl, ba.Refine(), ba.Gauge.first_pose_and_scale(),
                      opt(loss="huber", loss_scale_px=2.0, linear_solver="pcg", covariance=False)),
        "outlier_rejection": (outl, ba.Refine(), ba.Gauge.first_pose_and_scale(),
                              opt(outlier_sigma=4.0, outlier_rounds=3)),
        "priors": (pos, ba.Refine(), ba.Gauge.controlled(), opt()),
        "fixed_subset": (gcp, ba.Refine(intrinsics=("f", "k1"), fixed_images=(2,),
                                        fixed_points=(0, 5, 9)), ba.Gauge.controlled(), opt()),
        "two_groups_one_fixed": (two, ba.Refine(fixed_cameras=(1,)),
                                 ba.Gauge.first_pose_and_scale(), opt()),
        "points_fixed": (gcp, ba.Refine(points=False), ba.Gauge.controlled(), opt()),
    }


def record(result) -> dict:
    p = result.problem
    s = result.summary
    d = dict(final_cost=s.final_cost, initial_cost=s.initial_cost, iterations=s.iterations,
             termination=s.termination, sigma0=s.sigma0,
             intrinsics=np.asarray(p.intrinsics).tolist(),
             quat_wxyz=np.asarray(p.quat_wxyz).tolist(),
             translation=np.asarray(p.translation).tolist(),
             points=np.asarray(p.points).tolist(),
             num_outliers_rejected=s.num_outliers_rejected)
    if result.intrinsics_report:
        d["intrinsics_sigma"] = [np.asarray(g["sigma"]).tolist() for g in result.intrinsics_report]
    return d


def main():
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxcal.ba as ba

    out = {}
    for name, (problem, refine, gauge, options) in cases().items():
        res = ba.solve(problem, refine=refine, gauge=gauge, options=options, throw=False)
        out[name] = record(res)
        print(f"{name:24s} {res.summary.brief()}")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    doc = dict(script="tests/reference/make_ba_golden.py", core_commit=commit.strip(),
               date=datetime.date.today().isoformat(), jax=jax.__version__, cases=out)
    OUT.write_text(json.dumps(doc, indent=1))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
