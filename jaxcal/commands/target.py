"""`jaxcal target --pattern chessboard --squares 10x7 --square 25 --out board.svg`: a printable
calibration target at exact scale (SVG or PDF) with a scale bar, a caption and a JSON sidecar
(`board.json`) holding the matching `jaxcal calibrate` options."""

from __future__ import annotations


def register(sub) -> None:
    from ._common import OVERWRITE_HELP, defaults_formatter

    p = sub.add_parser("target", help="draw a printable calibration target (SVG/PDF, exact mm)",
                       description="Draw a chessboard, ChArUco board or circle grid at exact scale "
                                   "(sizes in mm), with a scale bar to check the print and a caption "
                                   "giving the matching `jaxcal calibrate` options; a JSON sidecar "
                                   "<stem>.json beside --out records the board and the command.",
                       formatter_class=defaults_formatter())
    p.add_argument("--pattern", choices=("chessboard", "charuco", "circles", "acircles"),
                   default="chessboard", help="target type")
    p.add_argument("--squares", required=True, metavar="COLSxROWS",
                   help="squares per row x per column (chessboard, ChArUco: 10x7 squares = 9x6 "
                        "inner corners), or circles (circle grids, OpenCV patternSize)")
    p.add_argument("--square", type=float, required=True, metavar="MM",
                   help="square side, or circle spacing, in mm")
    p.add_argument("--marker", type=float, default=None, metavar="MM", help="ChArUco marker side (mm)")
    p.add_argument("--dictionary", default="DICT_6X6_250", help="ArUco dictionary (ChArUco)")
    p.add_argument("--circle", type=float, default=None, metavar="MM",
                   help="circle diameter (mm; default half the spacing)")
    p.add_argument("--margin", type=float, default=20.0, metavar="MM",
                   help="white border on each side (mm); the scale bar and caption need >= 10")
    p.add_argument("--page", default=None, metavar="A4|A3|letter|WxH",
                   help="check that the sheet fits this page (mm for WxH)")
    p.add_argument("--out", required=True, metavar="FILE", help="board.svg or board.pdf")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..calib.checkerboard import parse_size
    from ..design.target import make_target, sidecar_path, write_target
    from ._common import CLIError

    out = Path(args.out)
    if out.suffix.lower() not in (".svg", ".pdf"):
        raise CLIError(f"--out {out}: the file name must end in .svg or .pdf.")
    if out.is_dir():
        raise CLIError(f"--out {out} is a folder; give a file name ending in .svg or .pdf.")
    side = sidecar_path(out)
    existing = [str(p) for p in (out, side) if p.exists()]
    if existing and not args.overwrite:
        raise CLIError(f"--out: {', '.join(existing)} exist(s); pass --overwrite to replace.")
    try:
        squares = parse_size(args.squares, "--squares")
        sheet = make_target(args.pattern, squares, args.square, marker_mm=args.marker,
                            dictionary=args.dictionary, circle_mm=args.circle, margin_mm=args.margin,
                            page=args.page)
        drawing, side = write_target(sheet, out)
    except ValueError as e:
        raise CLIError(str(e)) from None
    except OSError as e:
        raise CLIError(f"--out {out}: cannot write ({e.strerror or e}); choose another place.") from None
    W, H = sheet.sheet_size_mm
    print(f"{sheet.describe()}; sheet {W:.2f} x {H:.2f} mm"
          + (f", scale bar {sheet.scale_bar_mm:g} mm" if sheet.scale_bar_mm else ", no scale bar "
             "(--margin < 10 mm)"))
    print(f"wrote {drawing} and {side}; calibrate with:\n  {sheet.calibrate_command()}")
    print("print at 100 % (no 'fit to page') and check the scale bar with a ruler")
    return 0
