"""Dome effect: why self-calibrating a nadir UAV block bends the terrain, and what fixes it.

Simulates a 200 m x 200 m block flown at 100 m with a 20 MP camera, weak control (4 corner
GCPs and standalone GNSS), and adjusts it with jaxcal's bundle adjuster three ways: nadir-only
self-calibration, self-calibration with 30 deg obliques at every 4th station, and the true
camera with a deliberately wrong k1 (dk1 = +0.005) held fixed, which shows the dome law
dz = dk1 D^2 / (4 H). The two self-calibrations run as small Monte Carlo experiments (several
noise draws), since one draw's dome has a random sign. Prints check-point Z RMSE, the posterior
(expected) Z sigma, the fitted dome amplitude (mean +- standard error over the draws, 'not
significant' within two standard errors of zero) and the dome law's prediction, and writes a
Z-error heat map to --out.

Run: python examples/04_dome_effect.py [--quick] [--out DIR]   (about 1-2 min on a laptop CPU
the first time, mostly compilation; --quick uses a smaller block).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller block (fewer tie points and images)")
    ap.add_argument("--out", default="dome_effect_out", help="folder for the heat map PNG")
    args = ap.parse_args(argv)

    from jaxcal.runtime.compile import fast_compile

    fast_compile()  # quick XLA compiles: this example is compile-dominated
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.report.metrics import predicted_dome_m
    from jaxcal.report.plots import plot_dome_heatmaps
    from jaxcal.sim import BlockDesign, NoiseSpec, Scenario, Terrain
    from jaxcal.sim.dome import Suite, run_suite

    size, height = (160.0, 80.0) if args.quick else (200.0, 100.0)
    base = BlockDesign(width_m=size, length_m=size, height_m=height,
                       num_tie_points=400 if args.quick else 800,
                       terrain=Terrain(kind="undulating", amplitude_m=3.0, wavelength_m=250.0))
    weak = NoiseSpec(sigma_px=0.5, position_sigma_m=3.0)
    dk1 = 0.005
    trials = 4 if args.quick else 8  # "loop": each trial reuses the compiled solve of its block
    suite = Suite("dome effect example", (
        Scenario("nadir_selfcal", "nadir, self-calibration", base, weak, "self", trials=trials, mc_method="loop"),
        Scenario("selfcal_obliques", "+ 30 deg obliques", base.replace(oblique_every=4), weak, "self",
                 trials=trials, mc_method="loop"),
    ), (Scenario("dk1_fixed", "k1 + dk1 held fixed", base, weak, "dk1_fixed", dk1=dk1),))
    out = run_suite(suite, progress=print)
    rep = out["report"]
    print(f"\n{'scenario':18s} {'Z RMSE mm':>10s} {'Z sigma mm':>11s}  dome mm (mean +- std. error over draws)")
    for s in rep["scenarios"] + rep["dome_law_scenarios"]:
        se = s["dome_amplitude_se_m"]
        dome = f"{1000 * s['dome_amplitude_m']:+.1f}" + ("" if se is None else f" +- {1000 * se:.1f}")
        draws = s["dome_draws"]
        print(f"{s['name']:18s} {1000 * s['z_rmse_m']:10.1f} {1000 * s['z_sigma_posterior_m']:11.1f}  "
              f"{dome} ({s['dome_shape']}, {draws} draw{'s' if draws > 1 else ''})")
    e = rep["dome_law"][0]
    print(f"dome law: dk1 = {dk1:+g}, D = {size:g} m, H = {height:g} m -> predicted "
          f"{1000 * predicted_dome_m(dk1, size, height):+.1f} mm, measured {1000 * e['measured_m']:+.1f} mm")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    res = out["results"] + out["dome_results"]
    png = plot_dome_heatmaps([{"name": r.metrics["name"], "check_xyz": r.block.check_xyz, "dz": r.check_errors[:, 2],
                               "dome_amplitude_m": r.metrics["dome_amplitude_m"],
                               "dome_amplitude_se_m": r.metrics["dome_amplitude_se_m"],
                               "dome_shape": r.metrics["dome_shape"], "draws": r.metrics["dome_draws"],
                               "group": "dome law" if r in out["dome_results"] else "self-calibration"}
                              for r in res], Path(args.out) / "dome_heatmap.png")
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
