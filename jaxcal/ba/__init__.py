"""Self-calibrating bundle adjustment (problem data, options, the optimistix Schur solve)."""

from .problem import BundleProblem as BundleProblem
from .config import Refine as Refine, Gauge as Gauge, SolveOptions as SolveOptions
from .solve import solve as solve, make_core as make_core, Core as Core
from .solve import BundleResult as BundleResult, Summary as Summary, SolveError as SolveError
