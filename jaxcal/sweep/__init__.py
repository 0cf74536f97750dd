"""Scenario sweeps: a grid of simulator scenario parameters x Monte Carlo trials, run as Dask
tasks (`jaxcal sweep CONFIG --out DIR`); see config.py (the file format) and run.py."""

from .config import load_sweep as load_sweep
from .config import sweep_keys as sweep_keys
from .run import run_sweep as run_sweep
from .run import read_results as read_results
from .run import SweepError as SweepError
