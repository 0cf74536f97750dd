"""Target detection on rendered boards warped by a known homography: chessboard (classic and
SB detectors), ChArUco (full and partial views) and both circle grids find the right points
in the right order, within a fraction of a pixel of the truth."""

import numpy as np
import pytest

from jaxcal.calib import Board, detect_board
from jaxcal.calib.zhang import _apply_h

cv2 = pytest.importorskip("cv2")
pytestmark = pytest.mark.opencv

SQ = 40  # px per square on the canvas
MARGIN = 60
# canvas -> image: shrink, shift and a mild perspective
H = np.array([[0.62, 0.08, 40.0], [-0.05, 0.6, 50.0], [1.2e-4, -0.8e-4, 1.0]])


def _warp(canvas):
    return cv2.warpPerspective(canvas, H, (640, 480), flags=cv2.INTER_AREA, borderValue=255)


def _chessboard_canvas(board):
    sx, sy = board.cols + 1, board.rows + 1
    c = np.full((sy * SQ + 2 * MARGIN, sx * SQ + 2 * MARGIN), 255, np.uint8)
    for r in range(sy):
        for k in range(sx):
            if (r + k) % 2 == 0:
                c[MARGIN + r * SQ : MARGIN + (r + 1) * SQ, MARGIN + k * SQ : MARGIN + (k + 1) * SQ] = 0
    # inner corner (0, 0) lies between canvas pixels MARGIN + SQ - 1 and MARGIN + SQ
    truth = board.object_points()[:, :2] / board.square_m * SQ + MARGIN + SQ - 0.5
    return c, truth


@pytest.mark.parametrize("detector", ["classic", "sb"])
def test_chessboard_corners_are_found_in_order_to_a_fraction_of_a_pixel(detector):
    board = Board("chessboard", 9, 6, 0.025)
    canvas, truth = _chessboard_canvas(board)
    det = detect_board(_warp(canvas), board, detector=detector)
    assert det.found and det.num_points == 54
    expect = _apply_h(H, truth)
    err = np.linalg.norm(det.pixels - expect, axis=1)
    if err.max() > 5:  # OpenCV may start at the opposite corner of a symmetric board
        err = np.linalg.norm(det.pixels[::-1] - expect, axis=1)
    assert err.max() < 0.3


def test_a_grey_frame_has_no_pattern():
    det = detect_board(np.full((480, 640), 128, np.uint8), Board(), image="grey.png")
    assert not det.found and det.message == "pattern not found, skipped"


def _charuco_canvas(board, SQ=80):  # markers need ~3 px per bit after the warp
    cb = cv2.aruco.CharucoBoard((board.cols + 1, board.rows + 1), board.square_m, board.marker_m,
                                cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    size = ((board.cols + 1) * SQ + 2 * MARGIN, (board.rows + 1) * SQ + 2 * MARGIN)
    canvas = cb.generateImage(size, marginSize=MARGIN)
    truth = board.object_points()[:, :2] / board.square_m * SQ + MARGIN - 0.5
    return canvas, truth


def test_charuco_corners_carry_their_ids_and_positions():
    board = Board("charuco", 4, 6, 0.04, 0.02, "DICT_6X6_250")
    canvas, truth = _charuco_canvas(board)
    det = detect_board(_warp(canvas), board)
    assert det.found and sorted(det.point_ids) == list(range(24))
    err = np.linalg.norm(det.pixels - _apply_h(H, truth[det.point_ids]), axis=1)
    assert err.max() < 0.3


def test_partial_charuco_views_are_used_with_the_visible_ids():
    board = Board("charuco", 4, 6, 0.04, 0.02, "DICT_6X6_250")
    canvas, truth = _charuco_canvas(board)
    canvas[canvas.shape[0] // 2 :, :] = 255  # lower half of the board hidden
    det = detect_board(_warp(canvas), board)
    assert det.found and 6 <= det.num_points < 24
    rows, _ = board.grid_index(det.point_ids)
    assert rows.max() < 3
    err = np.linalg.norm(det.pixels - _apply_h(H, truth[det.point_ids]), axis=1)
    assert err.max() < 0.3


@pytest.mark.parametrize("pattern,size", [("circles", (7, 5)), ("acircles", (4, 9))])
def test_circle_grid_centres_are_found_in_board_order(pattern, size):
    board = Board(pattern, *size, 0.02)
    obj = board.object_points()[:, :2] / board.square_m * SQ + MARGIN
    canvas = np.full((int(obj[:, 1].max()) + MARGIN + 1, int(obj[:, 0].max()) + MARGIN + 1), 255, np.uint8)
    for x, y in obj:
        cv2.circle(canvas, (int(x), int(y)), SQ // 4 if pattern == "circles" else SQ // 3, 0, -1,
                   lineType=cv2.LINE_AA)
    det = detect_board(_warp(canvas), board)
    assert det.found and det.num_points == board.num_points
    expect = _apply_h(H, obj)
    err = np.linalg.norm(det.pixels - expect, axis=1)
    if err.max() > 5:
        err = np.linalg.norm(det.pixels[::-1] - expect, axis=1)
    assert err.max() < 0.6


def test_board_definition_errors_name_the_option():
    with pytest.raises(ValueError, match="marker_m"):
        Board("charuco", 4, 6, 0.04)
    with pytest.raises(ValueError, match="pattern"):
        Board("hexagons", 4, 6, 0.04)
    with pytest.raises(ValueError, match="Unknown ArUco dictionary"):
        Board("charuco", 4, 6, 0.04, 0.02, "DICT_9X9_1")
