"""Self-calibrating bundle adjustment (problem data, options, the optimistix Schur solve)."""

from .problem import BundleProblem as BundleProblem
from .config import Refine as Refine, Gauge as Gauge, SolveOptions as SolveOptions
