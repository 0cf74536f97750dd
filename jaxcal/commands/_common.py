"""Shared CLI helpers: user-facing errors and the output folder of every writing command."""

from __future__ import annotations

import os

OVERWRITE_HELP = "replace an existing --out (never merged)"


class CLIError(Exception):
    """An error the CLI prints as one line (what, where, how to fix) and exits 2 on."""


def output_folder(out: str | os.PathLike, overwrite: bool = False):
    """A checked `jaxcal._fileio.OutputFolder` for --out: refuses a file, a non-empty folder
    without --overwrite and an unwritable place now, before any work (CLIError)."""
    from .._fileio import OutputFolder

    folder = OutputFolder(out, overwrite)
    try:
        folder.check()
    except ValueError as e:
        raise CLIError(str(e)) from None
    return folder


def defaults_formatter():
    """An argparse formatter that appends "(default: X)" where X says something (not for
    flags, None, empty strings or help that states its default already)."""
    import argparse

    class Formatter(argparse.HelpFormatter):
        def _get_help_string(self, action):
            h = action.help or ""
            d = action.default
            if ("default" in h or d in (None, False, "", argparse.SUPPRESS) or action.required
                    or isinstance(action, argparse._StoreTrueAction)):
                return h
            return f"{h} (default: {d})"

    return Formatter


def add_board_options(p, *, pattern_default: str | None = "chessboard",
                      square_default: float | None = 0.025) -> None:
    """The calibration-target options of calibrate, calibrate-rig and plan-calibration (read
    back by `jaxcal.calib.board_from_options`)."""
    p.add_argument("--pattern", choices=("chessboard", "charuco", "circles", "acircles"),
                   default=pattern_default, help="calibration target type")
    p.add_argument("--inner-corners", default=None, metavar="COLSxROWS",
                   help="chessboard inner corners (OpenCV patternSize, e.g. 9x6) or circle-grid size")
    p.add_argument("--squares", default=None, metavar="COLSxROWS",
                   help="ChArUco squares (e.g. 5x7); alternative to --inner-corners (= squares - 1)")
    p.add_argument("--square", type=float, default=square_default,
                   help="square side / circle spacing (m)")
    p.add_argument("--marker", type=float, default=None, help="ChArUco marker side (m)")
    p.add_argument("--dictionary", default="DICT_6X6_250", help="ArUco dictionary (ChArUco)")
