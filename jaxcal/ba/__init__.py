"""Self-calibrating bundle adjustment (problem data, options, the optimistix Schur solve).

    result = ba.solve(problem, refine=ba.Refine(...), gauge=ba.Gauge.controlled(),
                      options=ba.SolveOptions(...), throw=True)
    core = ba.make_core(problem, refine, gauge, options); out = jax.vmap(core, ...)(values)

The solve is `optx.least_squares` with `SchurLM` (an `optx.AbstractGaussNewton` whose
`SchurDescent` eliminates the 3x3 point blocks; dense Cholesky or Schur-Jacobi PCG on the
reduced camera system) and Ceres's trust-region schedule and stopping rules.
"""

from .problem import BundleProblem as BundleProblem
from .config import Refine as Refine, Gauge as Gauge, SolveOptions as SolveOptions
from .solve import solve as solve, make_core as make_core, Core as Core
from .solve import BundleResult as BundleResult, Summary as Summary, SolveError as SolveError
