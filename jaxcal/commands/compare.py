"""`jaxcal compare BLOCK --gcp FILE --out DIR`: one real block re-adjusted under several
calibration strategies (self-calibration, reduced, EXIF nominal, pre-calibration fixed / prior,
transferred from half the block), compared by check points (or leave-one-out), dome fits,
height-difference surfaces and intrinsics. Argument parsing only: `jaxcal.block.compare`.

(That first paragraph is the command's --help text, kept as it was; the workflow itself is
`jaxcal.workflows.compare.compare_block`, which `jaxcal.block.compare` aliases.)
"""

from __future__ import annotations


from ._common import CLIError, add_control_statistics, check_camera_model, name_list


def register(sub) -> None:
    p = sub.add_parser("compare", help="calibration strategies compared on one real block with GCPs",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("block", metavar="BLOCK", help="a `jaxcal sfm` output folder or a COLMAP model folder")
    p.add_argument("--gcp", required=True, metavar="FILE", help="GCP / check-point file")
    p.add_argument("--calibration", metavar="calib.json", help="a pre-calibration (adds the fixed and prior strategies)")
    p.add_argument("--check", metavar="NAMES", default="", type=name_list, help="comma-separated GCP names used only as check points "
                   "(default: leave-one-out over the GCPs)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out (never merged)")
    add_control_statistics(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..workflows.compare import compare_block

    check_camera_model(args.camera_model)
    try:
        out = compare_block(args.block, args.out, gcp=args.gcp, calibration=args.calibration,
                            check=args.check,
                            overwrite=args.overwrite, gcp_accuracy=args.gcp_accuracy,
                            snooping=not args.no_snooping, snooping_alpha=args.snooping_alpha,
                            camera_model=args.camera_model,
                            progress=lambda m: print(f"jaxcal compare: {m}", flush=True))
    except ValueError as e:
        raise CLIError(str(e)) from None
    for s in out["recommendation"]:
        print(s)
    print(f"compare: {len(out['strategies'])} strategies, {out['num_compiled']} compiled, "
          f"{out['time_s']:.0f} s -> {args.out}/compare.md")
    return 0
