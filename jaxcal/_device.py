"""Moved to `jaxcal.runtime.device`; this name stays importable for existing scripts."""

import sys

from .runtime import device as _module

sys.modules[__name__] = _module
