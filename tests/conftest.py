import os

import jax

# float64 first thing, strict promotion so silent up/down-casts fail in tests.
jax.config.update("jax_enable_x64", True)
os.environ.setdefault("MPLBACKEND", "Agg")
# No persistent compilation cache inside the test process: the CLI tests (jaxcal.cli.main)
# would switch it on for every later test, and on this machine XLA:CPU once hung for good in
# executable.serialize() writing an entry (a rig term test of the full suite; CPU time stopped,
# the main thread in a futex). The in-memory cache still shares compiles within the run; tests
# that start jaxcal processes set JAXCAL_CACHE_DIR themselves.
os.environ.setdefault("JAXCAL_CACHE_DIR", "none")
# pycolmap's import installs glog's fatal-signal handler, which deadlocks instead of crashing
# when a fault hits inside a C++ exception's unwind (jaxcal.runtime.signals): loaded once here
# without it, so the tests' own `import pycolmap` lines find it loaded and keep the handlers.
from jaxcal.runtime.signals import import_pycolmap  # noqa: E402

import_pycolmap()
