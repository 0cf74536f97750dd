"""Which device jaxcal computes on: `use_device("cpu" | "gpu" | "auto")`, the library side of the
CLI's `--device` option.

JAX places new arrays and computations on `jax_default_device`; this sets it (float64 stays the
default on every device). "auto" takes the first GPU JAX sees, else the CPU. Asking for a GPU that
JAX does not see is a ValueError naming what it does see, and how to get one (the `cuda` extra:
`pip install -e '.[cuda]'`, jax's CUDA 12 wheels).
"""

from __future__ import annotations

DEVICES = ("cpu", "gpu", "auto")


def _gpus():
    import jax

    try:
        return jax.devices("gpu")
    except RuntimeError:  # no GPU backend in this jaxlib / on this machine
        return []


def use_device(kind: str = "auto"):
    """Make `kind` JAX's default device; returns the jax.Device chosen."""
    import jax

    if kind not in DEVICES:
        raise ValueError(f"device {kind!r} is unknown; choose one of {DEVICES}.")
    gpus = _gpus() if kind in ("gpu", "auto") else []
    if kind == "gpu" and not gpus:
        seen = ", ".join(f"{d.platform}:{d.id}" for d in jax.devices())
        raise ValueError(f"--device gpu: JAX sees no GPU (it sees {seen}); install jax's CUDA "
                         "wheels with pip install -e '.[cuda]' on a machine with an NVIDIA GPU, or "
                         "use --device cpu.")
    if kind == "auto" and not gpus:  # JAX's own default already is the CPU: change nothing
        return jax.devices()[0]
    dev = gpus[0] if gpus else jax.devices("cpu")[0]
    jax.config.update("jax_default_device", dev)
    return dev
