"""jaxcal: JAX photogrammetric self-calibrating bundle adjustment.

Importing jaxcal never changes global JAX config; call
``jax.config.update("jax_enable_x64", True)`` first (entry points refuse float32).

Layers, each importing only from its own line or the lines above it:

    runtime              process plumbing: float64, devices, compile options, BLAS threads
    camera, geometry     camera models (pure functions, a registry); rotations, rigid motions
    model                the data: BundleProblem, RigLayout, ControlPoints
    io                   readers and writers of the model (BAL, COLMAP, control files, CRS)
    ba                   the solver: plan, normal equations, LM, covariance
    block, calib, rig, sim, report, ...  built on the solver (control statistics, calibration)
    workflows            file in, files out: what each command runs (adjust, sfm, block, compare)
    commands, cli        argument parsing and printing only
"""

__version__ = "0.1.0"

# `import jaxcal` imports nothing heavy (the `jaxcal` program installs its Ctrl-C handler right
# after it, jaxcal._entry); these names load on first use
_LAZY = {"camera": (".camera", None), "require_x64": (".runtime.x64", "require_x64"),
         "use_device": (".runtime.device", "use_device")}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = importlib.import_module(module, __name__)
        return value if attr is None else getattr(value, attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
