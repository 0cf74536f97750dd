"""The `jaxcal` program's entry point: Ctrl-C is answered from the first instant.

The handler is installed before anything heavy is imported (jax, the camera models, the
commands). Until the command starts its work nothing has been written, so SIGINT ends the
process at once: one line, exit code 130, no traceback. Python's own KeyboardInterrupt would
be raised wherever the import happens to be, and inside a callback Python cannot propagate
it from (jax's gc callback) it is printed as "ignored" and the command runs on. Once the
command starts, `jaxcal.cli.main` hands SIGINT back to Python (KeyboardInterrupt, so the
outputs being built are removed) and to its watchdog.

This module imports only the standard library, and `jaxcal/__init__.py` imports nothing
heavy, so the handler is in place a few milliseconds after the interpreter starts.
"""

from __future__ import annotations

import os
import signal
import sys


def command_name(argv: list[str]) -> str:
    """"jaxcal <command>" for the first argument that is not an option ("jaxcal" without)."""
    cmd = next((a for a in argv if not a.startswith("-")), None)
    return f"jaxcal {cmd}" if cmd else "jaxcal"


def _early_interrupt(signum, frame) -> None:  # noqa: ARG001
    try:
        os.write(2, f"{command_name(sys.argv[1:])}: interrupted\n".encode())
    finally:
        os._exit(130)


_early_interrupt.jaxcal_early = True  # how jaxcal.cli recognises it (without importing this)


def main() -> int:
    """Install the early SIGINT handler, then import and run the command line."""
    try:
        signal.signal(signal.SIGINT, _early_interrupt)
    except ValueError:  # not the main thread: Python's own handling
        pass
    from .cli import main as cli_main

    return cli_main()
