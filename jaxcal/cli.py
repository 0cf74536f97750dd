"""The `jaxcal` command line: argument parsing only; every command is one library call.

Each subcommand lives in its own module under jaxcal/commands/ and defines
``register(subparsers)``, which adds its parser and sets ``func`` (args -> exit code).
Modules are discovered, so adding a command touches no shared file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys


def build_parser() -> argparse.ArgumentParser:
    from . import __version__, commands

    parser = argparse.ArgumentParser(
        prog="jaxcal",
        description="JAX photogrammetric bundle adjustment, self-calibration and dome-effect simulation.",
    )
    parser.add_argument("--version", action="version", version=f"jaxcal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"{commands.__name__}.{info.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from ._x64 import enable_x64_and_cache

    enable_x64_and_cache()
    from .commands._common import CLIError

    try:
        return int(args.func(args) or 0)
    except CLIError as e:
        print(f"jaxcal {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
