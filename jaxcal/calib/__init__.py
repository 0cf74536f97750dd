"""Planar-target (chessboard, ChArUco, circle grid) calibration: detection, Zhang
initialisation, refinement by the jaxcal adjuster, validation and writers."""

from .checkerboard import Board as Board
from .checkerboard import Detection as Detection
from .checkerboard import detect_board as detect_board
from .checkerboard import detect_images as detect_images
from .checkerboard import board_from_options as board_from_options
from .checkerboard import parse_size as parse_size
from .calibrate import CalibrationResult as CalibrationResult
from .calibrate import calibrate_checkerboard as calibrate_checkerboard
from .calibrate import calibrate_views as calibrate_views
from .calibrate import scale_to_resolution as scale_to_resolution
from .calibrate import PIXEL_ORIGIN as PIXEL_ORIGIN
from . import zhang as zhang
