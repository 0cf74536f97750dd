"""Record Ceres's result on Ladybug-49 once: tests/reference/ladybug_ceres.json.

Run:  PYTHONPATH=. python tests/reference/make_ladybug_ceres.py
Ceres (through pycolmap's native bundle adjuster, SPARSE_SCHUR, trivial loss, every camera
parameter and point free, no gauge fixing, function_tolerance 1e-6, max 100 iterations) on
/work/shared/data/bal/problem-49-7776-pre.txt.bz2 with the 10 points behind all their cameras
dropped (`read_bal(points_behind="drop")`, as every solver in benchmarks/bal.py). The cost is
Ceres's 0.5 * sum of squared pixel residuals; `final_cost_numpy` recomputes it with the
benchmark's independent numpy Snavely projection.
"""

import datetime
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
BAL = Path("/work/shared/data/bal/problem-49-7776-pre.txt.bz2")


def main():
    import pycolmap

    from benchmarks.bal import run_ceres
    from jaxcal.io.bal import bal_arrays_from_problem, read_bal

    problem = read_bal(BAL, points_behind="drop")
    out = run_ceres(bal_arrays_from_problem(problem), 1)
    ref = dict(
        script="tests/reference/make_ladybug_ceres.py", date=datetime.date.today().isoformat(),
        problem=BAL.name, points_behind="drop", num_cameras=problem.num_images,
        num_points=problem.num_points, num_observations=problem.num_observations,
        solver="Ceres SPARSE_SCHUR via pycolmap.create_default_ceres_bundle_adjuster",
        ceres_version=pycolmap.__ceres_version__, pycolmap_version=pycolmap.__version__,
        function_tolerance=1e-6, max_iterations=100,
        initial_cost=out["solver_initial_cost"], final_cost=out["solver_final_cost"],
        final_cost_numpy=out["final_cost"], iterations=out["iterations"],
        termination=out["termination"], solve_time_s=out["solve_s"])
    path = Path(__file__).with_name("ladybug_ceres.json")
    path.write_text(json.dumps(ref, indent=2) + "\n")
    print(json.dumps(ref, indent=2))


if __name__ == "__main__":
    main()
