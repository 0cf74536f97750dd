"""Moved to `jaxcal.runtime.x64`; this name stays importable for existing scripts."""

import sys

from .runtime import x64 as _module

sys.modules[__name__] = _module
