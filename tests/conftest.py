import os

import jax

# float64 first thing, strict promotion so silent up/down-casts fail in tests.
jax.config.update("jax_enable_x64", True)
os.environ.setdefault("MPLBACKEND", "Agg")
