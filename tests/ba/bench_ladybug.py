"""Ladybug-49 (and synthetic BAL) timing: jaxcal.ba.solve vs Ceres in the same process.

Run:  OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python tests/ba/bench_ladybug.py [ladybug|synthetic-50|
      synthetic-250] [cholesky] [pcg]
Ceres: pycolmap's native SPARSE_SCHUR bundle adjuster, 2 threads (benchmarks/bal.py run_ceres);
jaxcal: Gauge.free(), every parameter free, ftol 1e-6, covariance off; compile excluded from
"solve". Ceres runs before and after jaxcal so machine-load drift shows. OPENBLAS_NUM_THREADS=1
matters on a loaded machine: multi-threaded LAPACK under contention made a 441x441 Cholesky
50x slower. Not collected by pytest (benchmarks/bal.py is the full benchmark).
"""

import sys
import time

import jax

jax.config.update("jax_enable_x64", True)


def main(argv):
    import jaxcal.ba as ba
    from benchmarks.bal import ARRAY_KEYS, run_ceres
    from jaxcal.io.bal import bal_arrays_from_problem, problem_from_bal_arrays, read_bal

    name = argv[0] if argv else "ladybug"
    solvers = argv[1:] or ["cholesky"]
    if name == "ladybug":
        problem = read_bal("/work/shared/data/bal/problem-49-7776-pre.txt.bz2",
                           points_behind="drop")
        arrays = bal_arrays_from_problem(problem)
    else:
        from benchmarks.synthetic_bal import make_named
        arrays = make_named(name)
        problem = problem_from_bal_arrays(*(arrays[k] for k in ARRAY_KEYS))
    print(f"{name}: {problem.num_images} images, {problem.num_points} points, "
          f"{problem.num_observations} observations", flush=True)
    r = run_ceres(arrays, 1)
    print(f"ceres   solve {r['solve_s']:.2f} s  {r['iterations']} it  cost {r['solver_final_cost']:.8e}",
          flush=True)
    for ls in solvers:
        for rep in range(2):
            t = time.perf_counter()
            res = ba.solve(problem, refine=ba.Refine(), gauge=ba.Gauge.free(),
                           options=ba.SolveOptions(linear_solver=ls, covariance=False), throw=False)
            s = res.summary
            print(f"jaxcal[{ls}] solve {s.solve_time_s:.2f} s  compile {s.compile_time_s:.2f} s  "
                  f"{s.iterations} it  cost {s.final_cost:.8e}  {s.termination}  "
                  f"(wall {time.perf_counter() - t:.2f} s)", flush=True)
    r = run_ceres(arrays, 1)
    print(f"ceres   solve {r['solve_s']:.2f} s  {r['iterations']} it  cost {r['solver_final_cost']:.8e}",
          flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
