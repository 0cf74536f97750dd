"""`jaxcal calib-diff A.json B.json --out DIR`: are two calibrations of one camera different?

Compares two jaxcal calibration.json files of the same model and resolution (lab vs in-flight,
before vs after a temperature change): per-parameter differences and z scores, a chi-square
test on the combined covariance, and the image displacement over the sensor (raw and after the
best-fitting camera rotation). Writes DIR/diff.json, DIR/diff.md, DIR/displacement.png.
Argument parsing and printing only: the computation is `jaxcal.calib.diff.write_diff`.
"""

from __future__ import annotations

from ._common import OVERWRITE_HELP, CLIError, output_folder


def register(sub) -> None:
    p = sub.add_parser(
        "calib-diff",
        help="compare two calibrations of one camera: z scores, chi-square test, image displacement",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("a", metavar="A.json", help="first calibration.json (the reference)")
    p.add_argument("b", metavar="B.json", help="second calibration.json; differences are B - A")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --overwrite)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..calib.diff import write_diff

    folder = output_folder(args.out, args.overwrite)  # refuse early; nothing is left when an input is bad
    out = folder.out
    try:
        with folder as tmp:
            diff = write_diff(tmp, args.a, args.b)
    except ValueError as e:  # one line naming the file(s) and how to fix
        raise CLIError(str(e)) from None
    r = diff.report
    print(r["verdict"])
    rot = r["rotation_removed"]
    if r["max_displacement_px"] is not None and rot["max_displacement_px"] is not None:
        print(f"displacement over the sensor: max {r['max_displacement_px']:.4g} px, mean "
              f"{r['mean_displacement_px']:.4g} px; after the best rotation max "
              f"{rot['max_displacement_px']:.4g} px, mean {rot['mean_displacement_px']:.4g} px")
    if r["flagged"]:
        print(f"|z| > 3: {', '.join(r['flagged'])}")
    print(f"wrote {out / 'diff.json'}, {out / 'diff.md'}, {out / 'displacement.png'}")
    return 0
