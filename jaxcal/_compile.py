"""Moved to `jaxcal.runtime.compile`; this name stays importable for existing scripts."""

import sys

from .runtime import compile as _module

sys.modules[__name__] = _module
