"""`jaxcal design --config FILE --objective z_sigma_rms --vary oblique_tilt_deg,height_m --out DIR`:
optimise a planned UAV block by the gradient of its predicted accuracy (design.json,
design.toml, report.md, plan.png, history.png, sigma_map.png)."""

from __future__ import annotations


def register(sub) -> None:
    from ._common import OVERWRITE_HELP, defaults_formatter

    p = sub.add_parser("design", help="optimise a planned UAV block for predicted accuracy (gradient)",
                       description="Start from a simulator scenario (jaxcal simulate's TOML), predict the "
                                   "posterior sigma of the check points (or of an intrinsic) from the plan "
                                   "alone, and optimise continuous plan variables by its gradient within "
                                   "bounds, the stations held (fixed image count); discrete choices are "
                                   "enumerated around it. A brute-force grid of the same objective is the "
                                   "baseline; the designed plan is flown by the simulator (Monte Carlo) to "
                                   "check the prediction.",
                       formatter_class=defaults_formatter())
    p.add_argument("--config", required=True, metavar="FILE", help="scenario file (as jaxcal simulate --config)")
    p.add_argument("--scenario", default=None, metavar="NAME", help="which [[scenario]] (default: the first)")
    p.add_argument("--objective", default="z_sigma_rms",
                   help="z_sigma_rms, z_sigma_max, xy_sigma_rms (check points, m) or <param>_sigma "
                        "(a free intrinsic, e.g. k1_sigma)")
    p.add_argument("--vary", default="oblique_tilt_deg,height_m",
                   help="comma-separated continuous variables: height_m, oblique_tilt_deg, "
                        "second_height_m, tilt_deg, gcp_inset_m")
    p.add_argument("--bounds", default=None, metavar="NAME=LO:HI,...",
                   help="bounds of the varied variables (defaults: height_m 40:250, oblique_tilt_deg "
                        "0:55, second_height_m 40:300, tilt_deg 0:30, gcp_inset_m 0:60)")
    p.add_argument("--choices", action="append", default=[], metavar="NAME=V1,V2",
                   help="discrete choices to enumerate (repeatable): oblique_every, cross_strips, "
                        "gcp_layout, double_grid, forward_overlap, side_overlap")
    p.add_argument("--max-images", type=int, default=None, metavar="N", help="rule out choices with more images")
    p.add_argument("--grid", type=int, default=None, metavar="K",
                   help="grid-baseline points per variable (default: ~150 evaluations in all)")
    p.add_argument("--trials", type=int, default=32, help="Monte Carlo flights of the designed plan (0: none)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..design.network_design import design_network
    from ._common import CLIError, output_folder
    from .demo import progress_printer

    if args.max_images is not None and args.max_images < 2:
        raise CLIError(f"--max-images must be >= 2, got {args.max_images}.")
    folder = output_folder(args.out, args.overwrite)
    try:
        r = design_network(args.config, scenario=args.scenario, objective=args.objective,
                           vary=tuple(args.vary.split(",")), bounds=args.bounds, choices=args.choices,
                           max_images=args.max_images, grid_points=args.grid, trials=args.trials,
                           progress=progress_printer(), out=folder.out, overwrite=args.overwrite)
    except ValueError as e:
        raise CLIError(str(e)) from None
    for n in r.get("notes", []):
        print(f"note: {n}")
    mm = 1000.0 if r["objective_unit"] == "m" else 1.0
    u = " mm" if mm == 1000.0 else ""
    ini, opt = r["initial"], r["optimised"]
    print(f"{r['objective']}: initial {mm * ini['value']:.2f}{u} -> designed {mm * opt['value']:.2f}{u} "
          f"({opt['label']}: " + ", ".join(f"{k} {v:.1f}" for k, v in opt["params"].items()) + ")")
    g = r["grid_baseline"]
    if g["evaluations"]:
        print(f"grid baseline {mm * g['best_value']:.2f}{u} in {g['evaluations']} evaluations; gradient "
              f"{100 * r['gradient_vs_grid']:+.2f} % in {r['evaluations']}")
    mc = r["montecarlo"]
    if mc:
        print(f"Monte Carlo ({mc['trials']} trials): Z RMSE {1000 * mc['z_rmse_m']:.2f} mm vs predicted "
              f"{1000 * mc['predicted_z_sigma_m']:.2f} mm (ratio {mc['ratio']:.2f})")
    print(f"wrote {folder.out}/ (design.json, design.toml, report.md, plan.png, history.png, sigma_map.png)")
    return 0
