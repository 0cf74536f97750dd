"""Moved to `jaxcal.runtime.memory`; this name stays importable for existing scripts."""

import sys

from .runtime import memory as _module

sys.modules[__name__] = _module
