"""Printable calibration targets at exact scale: SVG or PDF, with a scale bar, a caption and a
JSON sidecar that gives the matching `jaxcal calibrate` options.

Geometry (`make_target`): everything is in millimetres on a sheet whose top-left corner is the
origin, x to the right, y down (SVG's frame); the board starts at (margin, margin). The sheet
is the board plus `margin_mm` on every side (so the SVG root width/height are exactly
board + 2 margin); the scale bar and caption sit in the bottom margin.

* chessboard: `squares` = squares per row x per column (10x7 -> OpenCV inner corners 9x6);
  square (0, 0), top left, is black.
* charuco: the layout of ``cv2.aruco.CharucoBoard((sx, sy), square, marker, dictionary)``
  (markers in the white squares, ids and positions from the board's getObjPoints/getIds);
  every marker module (bit) is drawn as rectangles, so the marker size is exact, not a raster.
* circles / acircles: `squares` = circles per row x per column (OpenCV patternSize; asymmetric:
  OpenCV's (4, 11) convention), `square_mm` the centre spacing as `jaxcal.calib.Board` defines
  it; black circles of diameter `circle_mm` (default half the spacing) on white, the first
  centre half a spacing inside the board's corner.

Output (`write_target`): `.svg` (root width/height in mm, viewBox in mm, exact rect/circle
elements) or `.pdf` (a small writer of our own: one page whose MediaBox is the sheet in points,
1 mm = 72 / 25.4 pt, rectangles and Bezier circles in a millimetre frame); plus a sidecar
`<stem>.json` with the board, the sizes and the `jaxcal calibrate` command line. `jaxcal
calibrate` has no `--board FILE` option: the sidecar's `calibrate_args` are what to pass.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ..calib.checkerboard import PATTERNS, Board, _aruco_dictionary

PAGES_MM = {"A4": (210.0, 297.0), "A3": (297.0, 420.0), "A2": (420.0, 594.0), "letter": (215.9, 279.4),
            "legal": (215.9, 355.6)}
PT_PER_MM = 72.0 / 25.4
SCALE_BARS_MM = (100.0, 50.0, 20.0, 10.0, 5.0)
MIN_ANNOTATION_MARGIN_MM = 10.0


@dataclasses.dataclass(frozen=True)
class TargetSheet:
    """A target laid out on its sheet (mm, origin top left, y down).

    shapes: ("rect", x, y, w, h) and ("circle", cx, cy, r), black; ("line", x0, y0, x1, y1,
        width) and ("text", x, y, size, string) for the annotations.
    board: the `jaxcal.calib.Board` (metres) that `jaxcal calibrate` detects.
    board_origin_mm: where the board's (0, 0) lies on the sheet (its object points are
        `board.object_points() * 1000 + board_origin_mm`).
    """

    pattern: str
    squares: tuple[int, int]
    square_mm: float
    marker_mm: float | None
    dictionary: str | None
    circle_mm: float | None
    margin_mm: float
    board_size_mm: tuple[float, float]
    sheet_size_mm: tuple[float, float]
    board_origin_mm: tuple[float, float]
    page: str | None
    shapes: tuple
    board: Board
    calibrate_args: tuple[str, ...]
    scale_bar_mm: float | None

    def calibrate_command(self) -> str:
        return "jaxcal calibrate IMAGES " + " ".join(self.calibrate_args)

    def describe(self) -> str:
        w, h = self.board_size_mm
        what = {"chessboard": "squares", "charuco": "squares", "circles": "circles",
                "acircles": "circles"}[self.pattern]
        s = f"{self.pattern} {self.squares[0]}x{self.squares[1]} {what}, "
        s += (f"square {_fmt(self.square_mm)} mm" if what == "squares"
              else f"spacing {_fmt(self.square_mm)} mm, circle {_fmt(self.circle_mm)} mm")
        if self.pattern == "charuco":
            s += f", marker {_fmt(self.marker_mm)} mm {self.dictionary}"
        return s + f"; board {_fmt(w)} x {_fmt(h)} mm"

    def sidecar(self) -> dict:
        """The JSON sidecar: board, sizes and the calibrate command."""
        b = self.board
        return dict(
            pattern=self.pattern, squares=list(self.squares), square_mm=self.square_mm,
            marker_mm=self.marker_mm, dictionary=self.dictionary, circle_mm=self.circle_mm,
            margin_mm=self.margin_mm, board_size_mm=list(self.board_size_mm),
            sheet_size_mm=list(self.sheet_size_mm), page=self.page, scale_bar_mm=self.scale_bar_mm,
            board=dict(pattern=b.pattern, cols=b.cols, rows=b.rows, square_m=b.square_m,
                       marker_m=b.marker_m, dictionary=b.dictionary),
            board_origin_mm=list(self.board_origin_mm),
            calibrate_args=list(self.calibrate_args), calibrate_command=self.calibrate_command())


def _fmt(v) -> str:
    """A length in mm as short exact text (6 decimals at most)."""
    s = f"{float(v):.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def parse_page(page: str | None) -> tuple[float, float] | None:
    """'A4' | 'A3' | 'letter' | ... | 'WxH' (mm) -> (w, h) mm; None -> None."""
    if page is None:
        return None
    for k, v in PAGES_MM.items():
        if str(page).lower() == k.lower():
            return v
    try:
        w, h = (float(x) for x in str(page).lower().split("x"))
    except ValueError:
        raise ValueError(f"--page must be one of {', '.join(PAGES_MM)} or WxH in mm (e.g. 300x200), "
                         f"got {page!r}.") from None
    if not (w > 0 and h > 0 and np.isfinite(w) and np.isfinite(h)):
        raise ValueError(f"--page WxH must be positive sizes in mm, got {page!r}.")
    return w, h


def _charuco_layout(sx: int, sy: int, square_mm: float, marker_mm: float, dictionary: str):
    """[(row, col, id)] of the markers of cv2's CharucoBoard, and the dictionary."""
    import cv2

    d = _aruco_dictionary(dictionary)
    cb = cv2.aruco.CharucoBoard((sx, sy), square_mm, marker_mm, d)
    out = []
    for corners, i in zip(cb.getObjPoints(), np.asarray(cb.getIds()).ravel()):
        c = np.asarray(corners, np.float64).reshape(4, 3)[:, :2].mean(0) / square_mm
        out.append((int(np.floor(c[1])), int(np.floor(c[0])), int(i)))
    return out, d


def _marker_rects(d, marker_id: int, x0: float, y0: float, size: float) -> list[tuple]:
    """Black modules of one ArUco marker (border included) as rects, merged along rows."""
    n = int(d.markerSize) + 2
    bits = d.generateImageMarker(marker_id, n, borderBits=1)  # one pixel per module
    cell = size / n
    rects = []
    for r in range(n):
        c = 0
        while c < n:
            if bits[r, c] == 0:
                c1 = c
                while c1 < n and bits[r, c1] == 0:
                    c1 += 1
                rects.append(("rect", x0 + c * cell, y0 + r * cell, (c1 - c) * cell, cell))
                c = c1
            else:
                c += 1
    return rects


def make_target(pattern: str, squares: tuple[int, int], square_mm: float, *,
                marker_mm: float | None = None, dictionary: str = "DICT_6X6_250",
                circle_mm: float | None = None, margin_mm: float = 20.0,
                page: str | None = None) -> TargetSheet:
    """Lay out a printable target.

    Args:
        pattern: "chessboard" | "charuco" | "circles" | "acircles".
        squares: (cols, rows): squares (chessboard, ChArUco) or circles (circle grids).
        square_mm: square side or circle spacing (mm).
        marker_mm, dictionary: ChArUco marker side (mm, < square_mm) and ArUco dictionary.
        circle_mm: circle diameter (default half the spacing).
        margin_mm: white border on every side; the scale bar and caption need >= 10 mm (below
            that they are left out and `scale_bar_mm` is None).
        page: "A4", "A3", "A2", "letter", "legal" or "WxH" (mm): the sheet must fit it (either
            orientation).

    Raises:
        ValueError: unknown pattern or dictionary (the valid names), marker >= square, sizes
        that are not positive, a sheet larger than `page` (both sizes stated).
    """
    if pattern not in PATTERNS:
        raise ValueError(f"--pattern must be one of {', '.join(PATTERNS)}, got {pattern!r}.")
    sx, sy = (int(v) for v in squares)
    for name, v in (("--square", square_mm), ("--margin", margin_mm)):
        if not (np.isfinite(v) and (v > 0 or (name == "--margin" and v == 0))):
            raise ValueError(f"{name} must be a positive length in mm, got {v}.")
    sq = float(square_mm)
    shapes: list[tuple] = []
    dict_name = None
    if pattern in ("chessboard", "charuco"):
        least = 3
        if min(sx, sy) < least:
            raise ValueError(f"--squares {sx}x{sy}: a {pattern} needs at least 3x3 squares "
                             f"(2x2 inner corners).")
        bw, bh = sx * sq, sy * sq
        if pattern == "chessboard":
            board = Board("chessboard", sx - 1, sy - 1, sq / 1000)
            for r in range(sy):
                for c in range(sx):
                    if (r + c) % 2 == 0:
                        shapes.append(("rect", c * sq, r * sq, sq, sq))
            args = ["--pattern", "chessboard", "--inner-corners", f"{sx - 1}x{sy - 1}"]
        else:
            if marker_mm is None:
                raise ValueError("--pattern charuco needs --marker MM (the marker side, smaller than "
                                 "--square).")
            if not (np.isfinite(marker_mm) and 0 < marker_mm < sq):
                raise ValueError(f"--marker must be > 0 and smaller than --square: got marker "
                                 f"{_fmt(marker_mm)} mm >= square {_fmt(sq)} mm; use e.g. --marker "
                                 f"{_fmt(0.75 * sq)}.")
            dict_name = dictionary if str(dictionary).startswith("DICT_") else f"DICT_{dictionary}"
            layout, d = _charuco_layout(sx, sy, sq, float(marker_mm), dict_name)
            if len(layout) > _dictionary_size(d):
                raise ValueError(f"{dict_name} holds {_dictionary_size(d)} markers, a {sx}x{sy} ChArUco "
                                 f"board needs {len(layout)}; choose a larger dictionary (e.g. DICT_6X6_1000).")
            white = {(r, c) for r, c, _ in layout}
            for r in range(sy):
                for c in range(sx):
                    if (r, c) not in white:
                        shapes.append(("rect", c * sq, r * sq, sq, sq))
            off = (sq - marker_mm) / 2
            for r, c, i in layout:
                shapes += _marker_rects(d, i, c * sq + off, r * sq + off, float(marker_mm))
            board = Board("charuco", sx - 1, sy - 1, sq / 1000, float(marker_mm) / 1000, dict_name)
            args = ["--pattern", "charuco", "--squares", f"{sx}x{sy}", "--marker",
                    _fmt(float(marker_mm) / 1000), "--dictionary", dict_name]
        origin = (0.0, 0.0)
    else:
        if min(sx, sy) < 2 or (pattern == "acircles" and sy < 3):
            raise ValueError(f"--squares {sx}x{sy}: a {pattern} grid needs at least "
                             f"{'2x3' if pattern == 'acircles' else '2x2'} circles.")
        dia = 0.5 * sq if circle_mm is None else float(circle_mm)
        limit = sq * (np.sqrt(2.0) if pattern == "acircles" else 1.0)
        if not (np.isfinite(dia) and 0 < dia < limit):
            raise ValueError(f"--circle must be > 0 and smaller than the distance of neighbouring "
                             f"centres ({_fmt(limit)} mm), got {_fmt(dia)} mm.")
        board = Board(pattern, sx, sy, sq / 1000)
        bw = (2 * sx if pattern == "acircles" else sx) * sq
        bh = sy * sq
        origin = (sq / 2, sq / 2)
        for x, y, _ in board.object_points() * 1000:
            shapes.append(("circle", x + origin[0], y + origin[1], dia / 2))
        args = ["--pattern", pattern, "--inner-corners", f"{sx}x{sy}"]
        circle_mm = dia
    args += ["--square", _fmt(sq / 1000)]
    m = float(margin_mm)
    W, H = bw + 2 * m, bh + 2 * m
    size = parse_page(page)
    if size is not None and not ((W <= size[0] + 1e-9 and H <= size[1] + 1e-9)
                                 or (W <= size[1] + 1e-9 and H <= size[0] + 1e-9)):
        raise ValueError(f"the target ({_fmt(W)} x {_fmt(H)} mm: board {_fmt(bw)} x {_fmt(bh)} mm + "
                         f"{_fmt(m)} mm margins) is larger than the page {page} ({_fmt(size[0])} x "
                         f"{_fmt(size[1])} mm); use a smaller --square, fewer --squares, a smaller "
                         f"--margin or a larger --page.")
    shapes = [(s[0], s[1] + m, s[2] + m, *s[3:]) if s[0] == "rect" else
              (s[0], s[1] + m, s[2] + m, s[3]) for s in shapes]
    sheet = TargetSheet(pattern, (sx, sy), sq, None if marker_mm is None or pattern != "charuco"
                        else float(marker_mm), dict_name, circle_mm if pattern in ("circles", "acircles")
                        else None, m, (bw, bh), (W, H), (origin[0] + m, origin[1] + m), page, (),
                        board, tuple(args), None)
    notes, bar = _annotations(sheet)
    return dataclasses.replace(sheet, shapes=tuple(shapes) + tuple(notes), scale_bar_mm=bar)


def _dictionary_size(d) -> int:
    return int(np.asarray(d.bytesList).shape[0])


def _annotations(sheet: TargetSheet):
    """Scale bar (with 5 ticks and its length) and two caption lines in the bottom margin."""
    m = sheet.margin_mm
    W, H = sheet.sheet_size_mm
    if m < MIN_ANNOTATION_MARGIN_MM:
        return [], None
    bw = sheet.board_size_mm[0]
    L = next((v for v in SCALE_BARS_MM if v <= bw), None)
    if L is None:
        return [], None
    y0 = H - m
    out = []
    yb = y0 + 0.3 * m
    lw = 0.3
    out.append(("line", m, yb, m + L, yb, lw))
    tick = 0.12 * m
    for k in range(6):
        x = m + k * L / 5
        out.append(("line", x, yb - tick, x, yb + (tick if k in (0, 5) else 0.0), lw))
    lines = [f"{_fmt(L)} mm  |  jaxcal target: {sheet.describe()}", sheet.calibrate_command()]
    font = min(3.0, 0.2 * m, (W - 2 * m) / (0.6 * max(len(s) for s in lines)))
    out.append(("text", m, yb + tick + 1.2 * font, font, lines[0]))
    out.append(("text", m, yb + tick + 2.5 * font, font, lines[1]))
    return out, L


# ----------------------------------------------------------------------------- writers


def _xml_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def to_svg(sheet: TargetSheet) -> str:
    """The sheet as an SVG document: width/height in mm, viewBox in mm."""
    W, H = sheet.sheet_size_mm
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{_fmt(W)}mm" '
           f'height="{_fmt(H)}mm" viewBox="0 0 {_fmt(W)} {_fmt(H)}">',
           f"<title>{_xml_escape(sheet.describe())}</title>",
           f"<desc>{_xml_escape(sheet.calibrate_command())}</desc>",
           f'<rect id="sheet" x="0" y="0" width="{_fmt(W)}" height="{_fmt(H)}" fill="#ffffff"/>',
           '<g id="board" fill="#000000" stroke="none" shape-rendering="crispEdges">']
    notes = []
    for s in sheet.shapes:
        if s[0] == "rect":
            out.append(f'<rect x="{_fmt(s[1])}" y="{_fmt(s[2])}" width="{_fmt(s[3])}" '
                       f'height="{_fmt(s[4])}"/>')
        elif s[0] == "circle":
            out.append(f'<circle cx="{_fmt(s[1])}" cy="{_fmt(s[2])}" r="{_fmt(s[3])}"/>')
        else:
            notes.append(s)
    out.append("</g>")
    out.append('<g id="annotations" fill="#000000" stroke="#000000">')
    for s in notes:
        if s[0] == "line":
            out.append(f'<line x1="{_fmt(s[1])}" y1="{_fmt(s[2])}" x2="{_fmt(s[3])}" y2="{_fmt(s[4])}" '
                       f'stroke-width="{_fmt(s[5])}"/>')
        else:
            out.append(f'<text x="{_fmt(s[1])}" y="{_fmt(s[2])}" font-family="Helvetica, Arial, '
                       f'sans-serif" font-size="{_fmt(s[3])}" stroke="none">{_xml_escape(s[4])}</text>')
    out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _pdf_text(s: str) -> str:
    s = s.encode("latin-1", "replace").decode("latin-1")
    return s.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")


def to_pdf(sheet: TargetSheet) -> bytes:
    """The sheet as a one-page PDF: MediaBox = sheet size in points (1 mm = 72/25.4 pt); the
    content is drawn in a millimetre frame with y down (matrix `k 0 0 -k 0 H`)."""
    W, H = sheet.sheet_size_mm
    k = PT_PER_MM
    kappa = 0.5522847498307936  # Bezier quarter circle
    ops = [f"{k:.10f} 0 0 {-k:.10f} 0 {H * k:.6f} cm", "0 g 0 G"]
    for s in sheet.shapes:
        if s[0] == "rect":
            ops.append(f"{s[1]:.6f} {s[2]:.6f} {s[3]:.6f} {s[4]:.6f} re f")
        elif s[0] == "circle":
            cx, cy, r = s[1:4]
            c = kappa * r
            ops.append(f"{cx + r:.6f} {cy:.6f} m "
                       f"{cx + r:.6f} {cy + c:.6f} {cx + c:.6f} {cy + r:.6f} {cx:.6f} {cy + r:.6f} c "
                       f"{cx - c:.6f} {cy + r:.6f} {cx - r:.6f} {cy + c:.6f} {cx - r:.6f} {cy:.6f} c "
                       f"{cx - r:.6f} {cy - c:.6f} {cx - c:.6f} {cy - r:.6f} {cx:.6f} {cy - r:.6f} c "
                       f"{cx + c:.6f} {cy - r:.6f} {cx + r:.6f} {cy - c:.6f} {cx + r:.6f} {cy:.6f} c f")
        elif s[0] == "line":
            ops.append(f"{s[5]:.6f} w {s[1]:.6f} {s[2]:.6f} m {s[3]:.6f} {s[4]:.6f} l S")
        else:  # text: flip the glyphs back upright inside the y-down frame
            ops.append(f"BT /F1 1 Tf {s[3]:.6f} 0 0 {-s[3]:.6f} {s[1]:.6f} {s[2]:.6f} Tm "
                       f"({_pdf_text(s[4])}) Tj ET")
    content = "\n".join(ops).encode("latin-1")
    objs = [b"<< /Type /Catalog /Pages 2 0 R >>",
            b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
            (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {W * k:.6f} {H * k:.6f}] "
             f"/Resources << /Font << /F1 5 0 R >> >> /Contents 4 0 R >>").encode(),
            b"<< /Length %d >>\nstream\n" % len(content) + content + b"\nendstream",
            b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>",
            (f"<< /Title ({_pdf_text(sheet.describe())}) /Subject ({_pdf_text(sheet.calibrate_command())}) "
             f"/Producer (jaxcal target) >>").encode("latin-1")]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objs, 1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % i + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objs) + 1)
    for off in offsets:
        out += b"%010d 00000 n \n" % off
    out += (b"trailer\n<< /Size %d /Root 1 0 R /Info %d 0 R >>\nstartxref\n%d\n%%%%EOF\n"
            % (len(objs) + 1, len(objs), xref))
    return bytes(out)


def sidecar_path(path: str | Path) -> Path:
    """`board.svg` -> `board.json` (the sidecar beside the drawing)."""
    return Path(path).with_suffix(".json")


def write_target(sheet: TargetSheet, path: str | Path) -> tuple[Path, Path]:
    """Write the drawing (.svg or .pdf, from the suffix) and its JSON sidecar atomically.

    Returns (drawing, sidecar). Raises ValueError for another suffix.
    """
    from .._fileio import atomic_write_bytes, atomic_write_text

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".svg":
        data = to_svg(sheet).encode("utf-8")
    elif suffix == ".pdf":
        data = to_pdf(sheet)
    else:
        raise ValueError(f"--out {path}: the file name must end in .svg or .pdf.")
    side = sidecar_path(path)
    atomic_write_text(side, json.dumps(dict(sheet.sidecar(), drawing=path.name), indent=2) + "\n")
    atomic_write_bytes(path, data)
    return path, side


def board_from_sidecar(path: str | Path) -> Board:
    """The `jaxcal.calib.Board` a sidecar describes (what `jaxcal calibrate` needs)."""
    with open(path) as f:
        b = json.load(f)["board"]
    return Board(b["pattern"], int(b["cols"]), int(b["rows"]), float(b["square_m"]),
                 b.get("marker_m"), b.get("dictionary"))
