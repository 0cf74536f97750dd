"""Self-calibrating bundle adjustment: problem -> plan -> solve.

    plan = ba.analyze(problem, refine, gauge, options)          # host, once (optional)
    result = ba.solve(problem, plan=plan)                        # reuses the plan, or:
    result = ba.solve(problem, refine=ba.Refine(...), gauge=ba.Gauge.controlled(),
                      options=ba.SolveOptions(execution="auto", ...), throw=True)
    core = ba.make_core(problem, refine, gauge, options); out = jax.vmap(core, ...)(data)

Modules: problem (BundleProblem), rig_layout (RigLayout: sensor and frame poses of a rig), config (Refine, Gauge, SolveOptions), plan (analyze,
Structure, Plan), gauge (datum analysis), data (ProblemData, Unknowns), terms (AbstractTerm
and the reprojection / GCP / camera-position / intrinsic terms), normal (block normal
equations), linear (the reduced camera system as a lineax operator and its solvers), lm (the
optimistix solver and Termination), covariance (the posterior covariance), execution (how the
compiled solve runs: fused, host-stepped or sharded; the one place that meets
`jaxcal.runtime`), adjustment (solve, make_core), result (Summary, BundleResult).

The solver modules import optimistix and build the compiled solve; they load on first use of
one of their names, so `import jaxcal.ba` for `BundleProblem` (which lives in `jaxcal.model`)
stays light.
"""

from .config import Gauge as Gauge, Refine as Refine, SolveOptions as SolveOptions
from ..model.problem import BundleProblem as BundleProblem
from ..model.rig_layout import RigLayout as RigLayout

_LAZY = {
    "solve": "adjustment", "make_core": "adjustment", "Core": "adjustment",
    "problem_data": "adjustment",
    "num_compiled": "adjustment",
    "BundleResult": "result", "Summary": "result", "SolveError": "result",
    "Termination": "lm", "SchurLevenbergMarquardt": "lm",
    "analyze": "plan", "Plan": "plan", "Structure": "plan",
    "AbstractTerm": "terms", "TermBlocks": "terms", "ReprojectionTerm": "terms",
    "Blocks": "terms", "Pose": "terms", "Intrinsics": "terms", "RowValues": "terms",
    "RigViewReprojection": "terms", "PointPrior": "terms", "CameraPositionPrior": "terms", "IntrinsicPrior": "terms",
    "ReducedCameraSystem": "linear", "BandedCholesky": "linear", "SchurJacobiPCG": "linear",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
