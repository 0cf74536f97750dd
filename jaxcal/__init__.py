"""jaxcal: JAX photogrammetric self-calibrating bundle adjustment.

Importing jaxcal never changes global JAX config; call
``jax.config.update("jax_enable_x64", True)`` first (entry points refuse float32).

Layers, each importing only from its own line or the lines above it:

    camera, geometry     camera models (pure functions, a registry); rotations, rigid motions
    model                the data: BundleProblem, RigLayout, ControlPoints
    io                   readers and writers of the model (BAL, COLMAP, control files, CRS)
    ba                   the solver: plan, normal equations, LM, covariance
    block, calib, rig, sim, report, ...  built on the solver (control statistics, calibration)
    workflows            file in, files out: what each command runs (adjust, sfm, block, compare)
    commands, cli        argument parsing and printing only
"""

__version__ = "0.1.0"

from . import camera as camera  # noqa: E402
from ._x64 import require_x64 as require_x64  # noqa: E402
from ._device import use_device as use_device  # noqa: E402
