"""The `jaxcal` command line: argument parsing only; every command is one library call.

Each subcommand lives in its own module under jaxcal/commands/ and defines
``register(subparsers)``, which adds its parser and sets ``func`` (args -> exit code).
Modules are discovered, so adding a command touches no shared file.

Exit codes: 0 success; 1 the job ran but its check failed; 2 bad input or usage (stderr: one
line, ``jaxcal <command>: error: ...``); 130 interrupted (Ctrl-C: ``jaxcal <command>:
interrupted``; outputs are built aside, so nothing half-written is left).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's error contract: one stderr line, exit 2 (no usage block); help
    text without the Markdown backticks of the docstrings it is taken from."""

    def __init__(self, *args, **kwargs):
        if kwargs.get("description"):
            kwargs["description"] = kwargs["description"].replace("`", "")
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__, commands

    parser = _Parser(
        prog="jaxcal",
        description="JAX photogrammetric bundle adjustment, self-calibration and dome-effect simulation.",
    )
    parser.add_argument("--version", action="version", version=f"jaxcal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"{commands.__name__}.{info.name}").register(sub)
    for p in sub.choices.values():  # every command computes with JAX: one device option for all
        p.add_argument("--device", choices=("cpu", "gpu", "auto"), default="auto",
                       help="where JAX computes: cpu, gpu (refused when JAX sees none) or auto "
                            "(a GPU when JAX sees one; default)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit code. Called without `argv` (the `jaxcal` program),
    Ctrl-C is answered at once even while XLA compiles (see `_sigint_watchdog`)."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # said by the command's parser, so the line names the command
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        sub.choices.get(args.command, parser).error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    name = f"jaxcal {args.command}"
    if argv is None:
        _sigint_watchdog(name)
    before_backend = getattr(args, "before_backend", None)
    if before_backend is not None:  # settings XLA reads only when its backend starts
        before_backend(args)
    from .runtime.x64 import enable_x64_and_cache

    enable_x64_and_cache()
    from .commands._common import CLIError

    try:
        from .runtime.device import use_device

        use_device(getattr(args, "device", "auto"))
    except ValueError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2

    try:
        if argv is None:
            _command_starting()
        return int(args.func(args) or 0)
    except CLIError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _interrupted(name)
        if argv is None:  # the program: skip the interpreter's teardown under XLA's threads
            os._exit(130)
        return 130
    except OSError as e:  # the file system said no (disk full, permissions): one line, not a traceback
        where = f" {e.filename}" if e.filename else ""
        print(f"{name}: error:{where}: {e.strerror or e}", file=sys.stderr)
        return 2


def _command_starting() -> None:
    """Until here the `jaxcal` program answered Ctrl-C at once (jaxcal._entry: nothing was
    written yet); from here on it is a KeyboardInterrupt again, so the command cleans up."""
    import signal

    if getattr(signal.getsignal(signal.SIGINT), "jaxcal_early", False):
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _interrupted(name: str) -> None:
    print(f"{name}: interrupted", file=sys.stderr, flush=True)
    sys.stdout.flush()


def _sigint_watchdog(name: str, grace_s: float = 1.0) -> None:
    """Ctrl-C for the `jaxcal` program. Python raises KeyboardInterrupt only when the main
    thread next runs Python code, which during an XLA compile or a running computation can be
    many seconds away (and an interpreter torn down under XLA's threads can segfault). The
    signal also wakes a thread (set_wakeup_fd is written from the C handler); if the main
    thread has not finished within `grace_s`, that thread removes the output folders being
    built (jaxcal._fileio), prints the one line and leaves with exit code 130 at once."""
    import signal
    import threading

    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except ValueError:  # not the main thread: Python's own handling only
        return

    def watch() -> None:
        while os.read(r, 1) != bytes([signal.SIGINT]):
            pass
        import time

        time.sleep(grace_s)  # the main thread's own KeyboardInterrupt cleans up first if it can
        from ._fileio import abandon_outputs

        abandon_outputs()
        _interrupted(name)
        os._exit(130)

    threading.Thread(target=watch, name="jaxcal-sigint", daemon=True).start()

    # A KeyboardInterrupt raised inside a callback Python cannot propagate (jax's gc callback,
    # a __del__) is "ignored" with a traceback on stderr; the watchdog above answers for it.
    default_hook = sys.unraisablehook

    def hook(u) -> None:
        if not issubclass(u.exc_type, KeyboardInterrupt):
            default_hook(u)

    sys.unraisablehook = hook


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
