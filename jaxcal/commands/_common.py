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


def add_control_statistics(g, *, camera_model: bool = True) -> None:
    """--gcp-accuracy, --snooping-alpha, --no-snooping (and --camera-model) on a command that
    adjusts a block with ground control (jaxcal.block.estimation, jaxcal.block.camera_model)."""
    g.add_argument("--gcp-accuracy", choices=("estimate", "file"), default=None,
                   help="GCP coordinate sigmas: estimate them as variance components, or keep "
                        "the file's / --gcp-sigma's (default: file where the control file "
                        "states accuracies or --gcp-sigma is given, else estimate)")
    g.add_argument("--snooping-alpha", type=_alpha, default=0.001, metavar="A",
                   help="significance of the data-snooping test of each marker observation and "
                        "GCP coordinate (default 0.001)")
    g.add_argument("--no-snooping", action="store_true",
                   help="do not test the control for blunders (every marker and coordinate kept)")
    if camera_model:
        g.add_argument("--camera-model", default=None, metavar="auto|NAME",
                       help="auto: test the additional parameters (k2, k3, p1, p2, b1, b2) and "
                            "adjust with the smallest sufficient model; NAME: adjust with that "
                            "model (default: the block's own)")


def _alpha(s: str) -> float:
    import argparse

    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability, got {s!r}") from None
    if not (0.0 < v < 0.5):
        raise argparse.ArgumentTypeError(f"expected a significance level in (0, 0.5), got {s!r}")
    return v


def name_list(s: str) -> tuple[str, ...]:
    """argparse type of a comma-separated list of names (--check): blanks dropped."""
    return tuple(n.strip() for n in s.split(",") if n.strip())


def check_camera_model(name) -> None:
    """CLIError unless `name` is None, "auto" or a registered camera model."""
    if name is None or name == "auto":
        return
    from ..camera import list_models

    known = [m.name for m in list_models()]
    if name not in known:
        raise CLIError(f"--camera-model {name!r}: use auto or one of {', '.join(known)}.")
