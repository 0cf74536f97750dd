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
