"""Calibration targets and their detection with OpenCV.

Targets (`Board`): chessboard (inner-corner grid), ChArUco (squares + ArUco markers; partial
views are used), symmetric and asymmetric circle grids. Board coordinates are metres in the
target plane (z = 0), point ids index `Board.object_points()`.

Pixel convention: detections are OpenCV's, the centre of the top-left pixel at (0, 0).

Detectors: chessboards use ``cv2.findChessboardCorners`` (adaptive threshold, normalised
image) followed by ``cv2.cornerSubPix`` (11x11 window, 30 iterations / 0.01 px), which is what
OpenCV's own calibration sample does (``detector="classic"``, the default); ``detector="sb"``
uses ``cv2.findChessboardCornersSB`` (sector-based, sub-pixel by itself). ChArUco boards use
``cv2.aruco.CharucoDetector``, circle grids ``cv2.findCirclesGrid``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

PATTERNS = ("chessboard", "charuco", "circles", "acircles")
DETECTORS = ("classic", "sb")


@dataclasses.dataclass(frozen=True)
class Board:
    """A planar calibration target.

    pattern: "chessboard" | "charuco" | "circles" | "acircles".
    cols, rows: chessboard: inner corners per row and per column (OpenCV's patternSize, e.g.
        9x6); circle grids: circles per row and per column (asymmetric: OpenCV's (4, 11)
        convention); ChArUco: inner corners too, i.e. squares - 1 in each direction.
    square_m: square side (chessboard, ChArUco) or circle spacing (m).
    marker_m, dictionary: ChArUco marker side (m) and ArUco dictionary name ("DICT_6X6_250").
    """

    pattern: str = "chessboard"
    cols: int = 9
    rows: int = 6
    square_m: float = 0.025
    marker_m: float | None = None
    dictionary: str | None = None

    def __post_init__(self):
        if self.pattern not in PATTERNS:
            raise ValueError(f"Board(pattern={self.pattern!r}) must be one of {PATTERNS}.")
        if self.cols < 2 or self.rows < 2:
            raise ValueError(f"Board(cols={self.cols}, rows={self.rows}) needs at least 2x2 points.")
        if not self.square_m > 0:
            raise ValueError(f"the square side (--square, Board(square_m=...)) must be positive, in "
                             f"metres, got {self.square_m}.")
        if self.pattern == "charuco":
            if self.marker_m is None or not 0 < self.marker_m < self.square_m:
                raise ValueError(
                    f"ChArUco: the marker side (--marker, Board(marker_m=...), m) must be > 0 and smaller than "
                    f"the square side (--square), got marker {self.marker_m} with square {self.square_m}.")
            _aruco_dictionary(self.dictionary or "DICT_6X6_250")

    @property
    def num_points(self) -> int:
        return self.cols * self.rows

    def object_points(self) -> np.ndarray:
        """(num_points, 3) board coordinates in metres, z = 0, in OpenCV's detection order
        (row-major: id = row * cols + col)."""
        r, c = np.mgrid[0 : self.rows, 0 : self.cols]
        r, c = r.ravel().astype(np.float64), c.ravel().astype(np.float64)
        if self.pattern == "acircles":
            x, y = (2 * c + r % 2) * self.square_m, r * self.square_m
        elif self.pattern == "charuco":
            # cv2 CharucoBoard.getChessboardCorners: first inner corner at (square, square).
            x, y = (c + 1) * self.square_m, (r + 1) * self.square_m
        else:
            x, y = c * self.square_m, r * self.square_m
        return np.stack([x, y, np.zeros_like(x)], -1)

    def grid_index(self, point_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of each point id; rows and columns are the board's straight lines."""
        ids = np.asarray(point_ids, dtype=np.int64)
        return ids // self.cols, ids % self.cols

    def describe(self) -> str:
        s = f"{self.pattern} {self.cols}x{self.rows}, {self.square_m * 1000:g} mm"
        if self.pattern == "charuco":
            s += f", marker {self.marker_m * 1000:g} mm, {self.dictionary or 'DICT_6X6_250'}"
        return s


@dataclasses.dataclass
class Detection:
    """The target as found in one image (pixels in OpenCV's convention, (0, 0) = centre of
    the top-left pixel)."""

    image: str
    found: bool
    pixels: np.ndarray  # (n, 2) float64
    point_ids: np.ndarray  # (n,) int, index into Board.object_points()
    width: int = 0
    height: int = 0
    touches_edge: bool = False
    message: str = ""

    @property
    def num_points(self) -> int:
        return int(len(self.point_ids))


def board_from_options(pattern: str, *, inner_corners: str | None = None,
                       squares: str | None = None, square: float, marker: float | None = None,
                       dictionary: str | None = None) -> "Board":
    """The Board of the command-line options every board-reading command shares: `--pattern`,
    `--inner-corners COLSxROWS` (chessboard, circles) or `--squares COLSxROWS` (ChArUco squares;
    inner corners = squares - 1), `--square` (m), `--marker` (m) and `--dictionary` (ChArUco).
    ValueError naming the option otherwise."""
    if pattern == "charuco":
        if squares:
            sx, sy = parse_size(squares, "--squares")
            cols, rows = sx - 1, sy - 1
        elif inner_corners:
            cols, rows = parse_size(inner_corners)
        else:
            raise ValueError("--pattern charuco needs --squares COLSxROWS (or --inner-corners).")
    else:
        if not inner_corners:
            raise ValueError(f"--pattern {pattern} needs --inner-corners COLSxROWS (e.g. 9x6).")
        cols, rows = parse_size(inner_corners)
    return Board(pattern, cols, rows, square, marker, dictionary if pattern == "charuco" else None)


def parse_size(text: str, what: str = "--inner-corners") -> tuple[int, int]:
    """'9x6' -> (9, 6); ValueError naming `what` otherwise."""
    try:
        a, b = str(text).lower().replace("*", "x").split("x")
        out = int(a), int(b)
    except ValueError:
        raise ValueError(f"{what} must look like COLSxROWS (e.g. 9x6), got {text!r}.") from None
    if min(out) < 1:
        raise ValueError(f"{what} must be positive, got {text!r}.")
    return out


def _aruco_dictionary(name: str):
    import cv2

    key = name if str(name).startswith("DICT_") else f"DICT_{name}"
    if not hasattr(cv2.aruco, key):
        known = sorted(k for k in dir(cv2.aruco) if k.startswith("DICT_"))
        raise ValueError(f"Unknown ArUco dictionary {name!r}; known: {known}.")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


def _touches_edge(pixels: np.ndarray, width: int, height: int, margin_px: float) -> bool:
    if len(pixels) == 0:
        return False
    x, y = pixels[:, 0], pixels[:, 1]
    return bool(np.any((x < margin_px) | (y < margin_px) | (x > width - 1 - margin_px)
                       | (y > height - 1 - margin_px)))


def detect_board(gray: np.ndarray, board: Board, *, image: str = "", detector: str = "classic",
                 edge_margin_px: float | None = None) -> Detection:
    """Find `board` in one greyscale (or BGR) image.

    Returns a Detection with `found=False` and a message when the pattern is not found; a
    ChArUco board counts as found with >= 6 corners. `touches_edge` is set when a point lies
    within `edge_margin_px` (default 2 % of the shorter side) of the frame border: such views
    matter for fisheye lenses, whose strongest distortion is there, and are flagged.
    """
    import cv2

    if detector not in DETECTORS:
        raise ValueError(f"detect_board(detector={detector!r}) must be one of {DETECTORS}.")
    if gray.ndim == 3:
        gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
    height, width = gray.shape[:2]
    margin = 0.02 * min(width, height) if edge_margin_px is None else edge_margin_px
    size = (board.cols, board.rows)
    empty = np.zeros((0, 2)), np.zeros((0,), np.int64)
    ids = None
    if board.pattern == "chessboard":
        if detector == "sb":
            ok, corners = cv2.findChessboardCornersSB(gray, size, cv2.CALIB_CB_EXHAUSTIVE
                                                      | cv2.CALIB_CB_ACCURACY)
        else:
            ok, corners = cv2.findChessboardCorners(
                gray, size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if ok:
                crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
                corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), crit)
    elif board.pattern in ("circles", "acircles"):
        flag = cv2.CALIB_CB_SYMMETRIC_GRID if board.pattern == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
        ok, corners = cv2.findCirclesGrid(gray, size, flags=flag)
    else:
        cb = cv2.aruco.CharucoBoard((board.cols + 1, board.rows + 1), board.square_m,
                                    board.marker_m, _aruco_dictionary(board.dictionary or "DICT_6X6_250"))
        corners, ids, _, _ = cv2.aruco.CharucoDetector(cb).detectBoard(gray)
        ok = corners is not None and ids is not None and len(ids) >= 6
    if not ok or corners is None:
        return Detection(image, False, *empty, width, height, message="pattern not found, skipped")
    pixels = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    point_ids = (np.asarray(ids, dtype=np.int64).ravel() if ids is not None
                 else np.arange(len(pixels), dtype=np.int64))
    edge = _touches_edge(pixels, width, height, margin)
    return Detection(image, True, pixels, point_ids, width, height, touches_edge=edge,
                     message="board touches the frame edge" if edge else "")


def detect_images(paths, board: Board, *, detector: str = "classic", log=None) -> list[Detection]:
    """Detect `board` in every image file; images where it is not found, and files OpenCV
    cannot read, are reported through `log` ("left07.jpg: pattern not found, skipped") and kept
    with `found=False` (OpenCV's calibration samples skip them the same way).

    Raises ValueError when no file is readable, or for images of different sizes (one camera,
    one resolution per calibration).
    """
    import cv2

    out: list[Detection] = []
    size = None
    for p in paths:
        p = Path(p)
        gray = cv2.imread(os.fspath(p), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            det = Detection(p.name, False, np.zeros((0, 2)), np.zeros(0, int),
                            message="cannot read the image (not an image or unsupported format), skipped")
            if log is not None:
                log(f"{p.name}: {det.message}")
            out.append(det)
            continue
        if size is None:
            size = gray.shape
        elif gray.shape != size:
            raise ValueError(f"{p.name}: image size {gray.shape[1]}x{gray.shape[0]} differs from "
                             f"the first image's {size[1]}x{size[0]}; calibrate one resolution at a "
                             f"time (see jaxcal.calib.scale_to_resolution).")
        det = detect_board(gray, board, image=p.name, detector=detector)
        if log is not None and det.message:
            log(f"{p.name}: {det.message}")
        out.append(det)
    if size is None:
        first = f" (e.g. {out[0].image})" if out else ""
        raise ValueError(f"none of the {len(out)} files is a readable image{first}; give JPEG, PNG or "
                         f"TIFF images of the target.")
    return out
