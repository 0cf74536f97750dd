"""jaxcal: JAX photogrammetric self-calibrating bundle adjustment.

Importing jaxcal never changes global JAX config; call
``jax.config.update("jax_enable_x64", True)`` first (entry points refuse float32).
"""

__version__ = "0.1.0"

from . import camera as camera  # noqa: E402
from ._x64 import require_x64 as require_x64  # noqa: E402
from ._device import use_device as use_device  # noqa: E402
