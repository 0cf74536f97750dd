"""Moved to `jaxcal.runtime.blas`; this name stays importable for existing scripts."""

import sys

from .runtime import blas as _module

sys.modules[__name__] = _module
