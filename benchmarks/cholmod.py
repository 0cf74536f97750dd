"""SuiteSparse CHOLMOD (through `sparsax`) against jaxcal's own host sparse Cholesky
(`jaxcal.ba.sparse.SymbolicCholesky`) on the reduced camera systems S of benchmark problems.

    python -m benchmarks.cholmod [--quick] [--repeats N] [--label LABEL]

S is assembled by jaxcal itself, as the solve does: the problem's plan (all intrinsics
refined, free gauge, as benchmarks/bal.py), the normal blocks at the start, the points
eliminated with Marquardt damping, `ReducedCameraSystem(...).coo()`. For every problem it times
the symbolic analysis and the numeric factorisation + solve of

* jaxcal: `SymbolicCholesky(n, rows, cols)` (cached per pattern in a solve), then `.solve`;
  jaxcal-blas1 the same with OpenBLAS at one thread, as a solve runs it (CHOLMOD's ATLAS, as
  sparsax bundles it, is single-threaded);
* cholmod-host: `sparsax_cpp.solve_np`, CHOLMOD on numpy arrays (what the drop-in,
  `benchmarks/_cholmod_dropin.py`, calls from its `pure_callback`); its symbolic analysis is the first call less a numeric one;
* cholmod-jit: `sparsax.solve` inside `jax.jit`, the XLA FFI custom call;
* cholmod-dropin: `CholmodCholesky().compute` inside `jax.jit`, the path a solve would take;
* dense: scipy `cho_factor` + `cho_solve` of the dense S (small systems only), the reference;

checks that the solutions agree (relative residual against the dense S, relative difference to
jaxcal's), and times CHOLMOD's selected inverse (`sparsax` `selinv`) with its camera blocks
checked against the dense inverse. With --solve, one whole `ba.solve` per UAV grid on each
factorisation. The values are perturbed in the last bits between repeats: sparsax keys a
numeric-factor cache on the values and would otherwise skip the factorisation.

The machine these run on may be shared: every figure is the minimum of the repeats (and the
median is kept beside it), with the process CPU time of the fastest call, which load from other
processes inflates much less than the wall time.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from .bal import ARRAY_KEYS, LADYBUG_CANDIDATES
from .synthetic_bal import make_named
from .uav_grid import make_uav_grid

RESULTS = Path(__file__).resolve().parent / "results"
LAMBDA = 1e-4  # LM damping of the assembled S: a late step, where S is worst conditioned
DENSE_MAX = 6000  # dense reference (and the selected inverse's check) up to this n
# name -> (generator of the BAL arrays, source)
PROBLEMS = {
    "ladybug-49": (None, "../shared/data/bal/problem-49-7776-pre.txt.bz2"),
    "synthetic-50": (lambda: make_named("synthetic-50"), "benchmarks/synthetic_bal.py"),
    "synthetic-250": (lambda: make_named("synthetic-250"), "benchmarks/synthetic_bal.py"),
    "uav-grid-400": (lambda: make_uav_grid(20, 20), "benchmarks/uav_grid.py: 20 strips x 20"),
    "uav-grid-1000": (lambda: make_uav_grid(25, 40), "benchmarks/uav_grid.py: 25 strips x 40"),
}
QUICK = ("ladybug-49", "synthetic-50", "uav-grid-400")
FULL = ("ladybug-49", "synthetic-50", "synthetic-250", "uav-grid-400", "uav-grid-1000")


# ----------------------------------------------------------------------------- systems


def _bal_problem(name):
    """(BundleProblem, info) of one benchmark problem, or None when its data file is missing."""
    from jaxcal.io.bal import problem_from_bal_arrays, read_bal

    make, source = PROBLEMS[name]
    if make is None:
        src = next((p for p in LADYBUG_CANDIDATES if p.exists()), None)
        if src is None:
            return None
        return read_bal(src, points_behind="drop"), {"source": str(src)}
    arrays = make()
    return problem_from_bal_arrays(*(arrays[k] for k in ARRAY_KEYS)), {"source": source, "seed": 0}


def reduced_camera_system(problem, lam=LAMBDA):
    """(n_c, rows, cols, vals) of S at the problem's start, by jaxcal's own assembly (the
    way `tests/ba/test_sparse.py` builds it): coo() emits each contribution once, in either
    orientation."""
    import jax
    import jax.numpy as jnp

    import jaxcal.ba as ba
    from jaxcal.ba import _kernels as K
    from jaxcal.ba import linear, normal
    from jaxcal.ba.adjustment import problem_data
    from jaxcal.ba.data import initial_unknowns
    from jaxcal.ba.plan import analyze

    opts = ba.SolveOptions(linear_solver="sparse_cholesky", covariance=False)
    plan = analyze(problem, ba.Refine(intrinsics="all"), ba.Gauge.free(), opts)
    st = plan.structure
    data = problem_data(plan, problem)
    b = normal.normal_blocks(st, initial_unknowns(st, data), data, data.pose_mask)
    lam = jnp.asarray(lam)
    Vinv = K.inv3(b.V + lam * jax.vmap(jnp.diag)(b.Dp))
    op = linear.ReducedCameraSystem(blocks=b, Vinv=Vinv, lam=lam, data=data, st=st)
    rows, cols, vals = (np.asarray(a) for a in op.coo())
    return int(st.n_c), rows, cols, vals


def symmetric_csr(n, rows, cols, vals):
    """The full symmetric S (scipy CSR) of coo() triplets ((r, c) and (c, r) are one entry)."""
    import scipy.sparse as sp

    lo, hi = np.minimum(rows, cols), np.maximum(rows, cols)
    L = sp.coo_matrix((vals, (hi, lo)), shape=(n, n)).tocsr()
    return (L + sp.triu(L.T, 1)).tocsr()


# ----------------------------------------------------------------------------- timing


def _timed(fn, *args):
    """(result, wall s, process CPU s) of one call."""
    c0, t0 = os.times(), time.perf_counter()
    out = fn(*args)
    t1, c1 = time.perf_counter(), os.times()
    return out, t1 - t0, (c1.user - c0.user) + (c1.system - c0.system)


def _perturbed(vals, k):
    """The values with their last bits changed (repeat k): a new numeric factorisation."""
    return None if vals is None else vals * (1.0 + 1e-13 * k)


def _repeat(fn, vals, b, repeats):
    """{min_s, median_s, cpu_s (of the fastest call), x (first repeat's solution)}."""
    walls, cpus, x = [], [], None
    for k in range(repeats):
        out, w, c = _timed(fn, _perturbed(vals, k + 1), b)
        if x is None:
            x = np.asarray(out)
        walls.append(w)
        cpus.append(c)
    i = int(np.argmin(walls))
    return {"min_s": walls[i], "median_s": statistics.median(walls), "cpu_s": cpus[i], "x": x}


def time_jaxcal(n, rows, cols, vals, b, repeats, blas1=False):
    """blas1: OpenBLAS at one thread, as a solve runs it (`execution.fused.run`)."""
    from jaxcal.ba.sparse import SymbolicCholesky
    from jaxcal.runtime.blas import blas_threads

    an, sym_s, sym_cpu = _timed(SymbolicCholesky, n, rows, cols)
    if blas1:
        with blas_threads(1):
            num = _repeat(an.solve, vals, b, repeats)
    else:
        num = _repeat(an.solve, vals, b, repeats)
    stats = {"flops": an.flops, "nnz_factor": an.nnz_factor, "supernodes": an.num_supernodes,
             "supervariables": an.num_nodes}
    return dict(num, symbolic_s=sym_s, symbolic_cpu_s=sym_cpu, **stats)


def time_cholmod_host(n, rows, cols, vals, b, repeats):
    import sparsax
    import sparsax_cpp

    ai, aj = np.minimum(rows, cols).astype(np.int32), np.maximum(rows, cols).astype(np.int32)
    sparsax.clear_cache()
    _, first_s, first_cpu = _timed(sparsax_cpp.solve_np, ai, aj, vals, b, sparsax.MODE_A)
    num = _repeat(lambda v, rhs: sparsax_cpp.solve_np(ai, aj, v, rhs, sparsax.MODE_A), vals, b,
                  repeats)
    return dict(num, first_call_s=first_s, symbolic_s=max(first_s - num["min_s"], 0.0),
                symbolic_cpu_s=max(first_cpu - num["cpu_s"], 0.0))


def time_cholmod_jit(n, rows, cols, vals, b, repeats):
    import jax
    import jax.numpy as jnp
    import sparsax

    ai = jnp.asarray(np.minimum(rows, cols), jnp.int32)
    aj = jnp.asarray(np.maximum(rows, cols), jnp.int32)
    f = jax.jit(lambda v, rhs: sparsax.solve(ai, aj, v, rhs))
    sparsax.clear_cache()
    _, first_s, _ = _timed(lambda v, rhs: f(v, rhs).block_until_ready(), jnp.asarray(vals), b)
    return dict(_repeat(lambda v, rhs: f(jnp.asarray(v), rhs).block_until_ready(), vals, b,
                        repeats), first_call_s=first_s)


def time_cholmod_dropin(n, rows, cols, vals, b, repeats):
    import jax
    import jax.numpy as jnp

    from ._cholmod_dropin import CholmodCholesky

    solver = CholmodCholesky()
    r, c = jnp.asarray(rows), jnp.asarray(cols)
    f = jax.jit(lambda v, rhs: solver.compute((r, c, v), rhs, {})[0])
    _, first_s, _ = _timed(lambda v, rhs: f(v, rhs).block_until_ready(), jnp.asarray(vals), b)
    return dict(_repeat(lambda v, rhs: f(jnp.asarray(v), rhs).block_until_ready(), vals, b,
                        repeats), first_call_s=first_s)


def time_dense(S, b, repeats):
    from scipy.linalg import cho_factor, cho_solve

    return _repeat(lambda _v, rhs: cho_solve(cho_factor(S, lower=True), rhs), None, b, repeats)


def selected_inverse(n, rows, cols, vals, S_dense, repeats):
    """CHOLMOD's selected inverse (time) and, when the dense S is at hand, the largest error of
    its entries on S's pattern (every camera's diagonal block among them) against the dense
    inverse, relative to
    sqrt(Sinv_ii Sinv_jj) (a correlation-scale error, invariant to the unknowns' units)."""
    from ._cholmod_dropin import selected_inverse as selinv

    walls = []
    for k in range(repeats):
        _, w, _ = _timed(selinv, n, rows, cols, _perturbed(vals, k + 1))
        walls.append(w)
    out = {"min_s": min(walls), "median_s": statistics.median(walls)}
    if S_dense is not None:
        z = selinv(n, rows, cols, vals)
        inv = np.linalg.inv(S_dense)
        d = np.sqrt(np.diag(inv))
        err = np.abs(z - inv[rows, cols]) / (d[rows] * d[cols])
        out["max_rel_err"] = float(err.max())
    return out


def _check(S, x, b, ref):
    """Relative residual against S, the normwise backward error (the residual against what
    rounding allows: S's condition number puts the relative residual itself at ~cond * eps),
    and the relative difference to the reference solution."""
    import scipy.sparse.linalg as spla

    r = S @ x - b
    return {"rel_residual": float(np.linalg.norm(r) / np.linalg.norm(b)),
            "backward_error": float(np.linalg.norm(r, 1) / (spla.norm(S, 1) * np.linalg.norm(x, 1)
                                                           + np.linalg.norm(b, 1))),
            "rel_diff_to_jaxcal": float(np.linalg.norm(x - ref) / np.linalg.norm(ref))}


def end_to_end(problem, jaxcal_first=False) -> dict:
    """One `ba.solve` (as benchmarks/bal.py: free gauge, all intrinsics, trivial loss) with
    linear_solver="sparse_cholesky" on jaxcal's host factorisation and on CHOLMOD, the latter by
    substituting `CholmodCholesky` where `lm.make_linear_solver` returns `SparseCholesky` (the
    hook the package itself would need); jaxcal_first: the order of the two (load on a shared
    machine drifts between them)."""
    import jax

    import jaxcal.ba as ba
    from jaxcal.ba import lm, sparse
    from ._cholmod_dropin import CholmodCholesky
    from jaxcal.runtime import executables

    from .bal import FTOL, MAX_ITERATIONS

    stock = lm.make_linear_solver

    def with_cholmod(st, options):
        return CholmodCholesky() if st.linear_solver == "sparse_cholesky" else stock(st, options)

    opts = ba.SolveOptions(loss="trivial", max_steps=MAX_ITERATIONS, ftol=FTOL, covariance=False,
                           linear_solver="sparse_cholesky")
    out = {}
    order = (("cholmod", with_cholmod), ("jaxcal", stock))
    for path, make in order[::-1] if jaxcal_first else order:
        sparse._CACHE.clear()
        # the compiled solve is kept per (structure, options), which do not name the linear
        # solver's class: drop it (and jax's trace caches) so each path compiles its own
        executables.clear()
        jax.clear_caches()
        lm.make_linear_solver = make
        try:
            t0 = time.perf_counter()
            res = ba.solve(problem, refine=ba.Refine(intrinsics="all"), gauge=ba.Gauge.free(),
                           options=opts, throw=False)
            wall = time.perf_counter() - t0
        finally:
            lm.make_linear_solver = stock
        s = res.summary
        out[path] = {"wall_s": wall, "solve_s": float(s.solve_time_s),
                     "compile_s": float(s.compile_time_s), "iterations": int(s.iterations),
                     "final_cost": float(s.final_cost), "termination": str(s.termination),
                     "host_sparse_analyses": len(sparse._CACHE)}  # 0: SparseCholesky unused
    return out


# ----------------------------------------------------------------------------- driver


def run_problem(name, repeats, selinv_repeats, solve=False, jaxcal_first=False):
    """One results row (None when the problem's data is missing); `solve`: also
    `end_to_end` (UAV grids only)."""
    t0 = time.perf_counter()
    got = _bal_problem(name)
    if got is None:
        print(f"skipping {name}: {LADYBUG_CANDIDATES[0]} is missing", file=sys.stderr)
        return None
    problem, info = got
    n, rows, cols, vals = reduced_camera_system(problem)
    S = symmetric_csr(n, rows, cols, vals)
    row = {"problem": name, **info, "num_images": int(problem.num_images),
           "num_observations": int(len(problem.obs_pixels)), "n_c": n, "coo_entries": len(rows),
           "nnz_S_lower": int((S.nnz + n) // 2), "build_s": time.perf_counter() - t0}
    b = np.random.default_rng(0).standard_normal(n)
    paths = {"jaxcal": time_jaxcal(n, rows, cols, vals, b, repeats),
             "jaxcal-blas1": time_jaxcal(n, rows, cols, vals, b, repeats, blas1=True),
             "cholmod-host": time_cholmod_host(n, rows, cols, vals, b, repeats),
             "cholmod-jit": time_cholmod_jit(n, rows, cols, vals, b, repeats),
             "cholmod-dropin": time_cholmod_dropin(n, rows, cols, vals, b, repeats)}
    S_dense = S.toarray() if n <= DENSE_MAX else None
    if S_dense is not None:
        paths["dense"] = time_dense(S_dense, b, repeats)
    ref = paths["jaxcal"]["x"]
    for p in paths.values():
        # the solution was computed with the first repeat's perturbed values
        p.update(_check(S * (1.0 + 1e-13), p.pop("x"), b, ref))
    row["paths"] = paths
    if selinv_repeats:
        row["selinv"] = selected_inverse(n, rows, cols, vals, S_dense, selinv_repeats)
    row["speedup_numeric_jaxcal_over_cholmod_host"] = (paths["jaxcal"]["min_s"]
                                                       / paths["cholmod-host"]["min_s"])
    if solve and name.startswith("uav-grid"):
        row["end_to_end"] = end_to_end(problem, jaxcal_first)
    return row


def _table(rows) -> str:
    head = (f"{'problem':15} {'n_c':>6} {'path':15} {'symbolic s':>10} {'numeric s':>10} "
            f"{'(median)':>9} {'cpu s':>7} {'rel resid':>9} {'bwd err':>8} {'vs jaxcal':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        for path, p in r["paths"].items():
            sym = p.get("symbolic_s")
            lines.append(f"{r['problem']:15} {r['n_c']:>6} {path:15} "
                         f"{'' if sym is None else f'{sym:.3f}':>10} {p['min_s']:>10.3f} "
                         f"{p['median_s']:>9.3f} {p['cpu_s']:>7.3f} {p['rel_residual']:>9.1e} "
                         f"{p['backward_error']:>8.1e} "
                         f"{p['rel_diff_to_jaxcal']:>9.1e}")
        s = r.get("selinv")
        err = f", max rel err on S's pattern {s['max_rel_err']:.1e}" if s and "max_rel_err" in s else ""
        jc = r["paths"]["jaxcal"]
        sel = f"selinv {s['min_s']:.3f} s{err}; " if s else ""
        lines.append(f"{'':15} {'':>6} {sel}jaxcal factor: "
                     f"{jc['flops']:.3g} flops, nnz(L) {jc['nnz_factor']}, "
                     f"{jc['supernodes']} supernodes")
        for path, e in r.get("end_to_end", {}).items():
            lines.append(f"{'':15} {'':>6} ba.solve on {path}: solve {e['solve_s']:.1f} s "
                         f"(compile {e['compile_s']:.1f} s), {e['iterations']} iterations, "
                         f"final cost {e['final_cost']:.10g}")
    return "\n".join(lines)


def _meta(args) -> dict:
    import jax
    import scipy
    import sparsax

    return {"benchmark": "cholmod", "date": datetime.datetime.now(datetime.timezone.utc)
            .isoformat(timespec="seconds"),
            "command": "python -m benchmarks.cholmod " + " ".join(sys.argv[1:]),
            "host": platform.node(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "jax": jax.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__, "sparsax": sparsax.__version__,
            "loadavg_start": os.getloadavg(), "repeats": args.repeats, "lambda": LAMBDA,
            "timing": "min_s is the minimum wall time over the repeats (the machine is shared "
                      "and noisy), median_s their median, cpu_s the process CPU time of the "
                      "fastest call; numeric = factorisation + solve, values perturbed in the "
                      "last bits between repeats so every call factorises",
            "cholmod_stats": "sparsax exposes no CHOLMOD statistics (flops, nnz(L), ordering "
                             "used); flops / nnz_factor are jaxcal's own factor's",
            "units": {"*_s": "s, lower is better", "flops": "of jaxcal's supernodal factor, "
                      "counted as sparse.py does (ns^3/3 + nr ns^2 + nr^2 ns per supernode)",
                      "cpu_s": "s of process CPU time (user + system, 10 ms resolution)", "max_rel_err": "|z - inv(S)_ij| / sqrt(inv_ii inv_jj)"}}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    ap.add_argument("--problems", nargs="+", choices=tuple(PROBLEMS), default=None)
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats (5; quick: 3)")
    ap.add_argument("--solve", action="store_true",
                    help="also one full ba.solve per UAV grid with each factorisation")
    ap.add_argument("--jaxcal-first", action="store_true", help="--solve: jaxcal's before CHOLMOD's")
    ap.add_argument("--selinv-repeats", type=int, default=2, help="0: no selected inverse")
    ap.add_argument("--label", default=None, help="results file suffix (default: the date)")
    args = ap.parse_args(argv)
    args.repeats = args.repeats or (3 if args.quick else 5)
    import jax

    jax.config.update("jax_enable_x64", True)
    names = args.problems or (QUICK if args.quick else FULL)
    meta = _meta(args)
    rows = [r for r in (run_problem(nm, args.repeats, args.selinv_repeats, args.solve,
                                     args.jaxcal_first) for nm in names)
            if r is not None]
    meta["loadavg_end"] = os.getloadavg()
    if "ladybug-49" in names and not any(r["problem"] == "ladybug-49" for r in rows):
        meta["missing"] = ["ladybug-49"]
    print(_table(rows))
    RESULTS.mkdir(exist_ok=True)
    label = args.label or datetime.date.today().isoformat()
    out = RESULTS / f"cholmod-{label}.json"
    out.write_text(json.dumps({"date": meta["date"], "meta": meta, "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
