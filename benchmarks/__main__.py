"""`python -m benchmarks [--only NAME] [args...]`: run benchmark modules of this package.

Every module here with a ``main(argv) -> int`` is a benchmark (e.g. ``bal``); the remaining
arguments (``--quick``, ...) are passed to it. Results go to benchmarks/results/.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import benchmarks

NOT_BENCHMARKS = {"synthetic_bal", "uav_grid"}  # problem generators, not benchmarks


def available() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__)
                  if not m.name.startswith("_") and m.name not in NOT_BENCHMARKS)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", add_help=True)
    ap.add_argument("--only", action="append", default=None, help=f"benchmark to run (of {available()})")
    args, rest = ap.parse_known_args(argv)
    # device re-runs the others on whatever JAX sees: only when asked for
    names = args.only or [n for n in available() if n != "device"]
    unknown = [n for n in names if n not in available()]
    if unknown:
        ap.error(f"unknown benchmark(s) {unknown}; available: {available()}")
    rc = 0
    for name in names:
        mod = importlib.import_module(f"benchmarks.{name}")
        if not hasattr(mod, "main"):
            continue
        rc |= int(mod.main(rest) or 0)
    return rc


if __name__ == "__main__":
    sys.exit(main())
