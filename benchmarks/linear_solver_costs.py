"""Rate constants of `jaxcal.ba.solver_cost`: each linear-solver path timed on generated
reduced camera systems, the constants fitted by least squares.

Run:  python -m benchmarks.linear_solver_costs [--quick] [--label NAME]

Reduced systems of image lattices (nx x ny images, 9 camera-side columns each as a BAL
image: pose and its own intrinsics; images within (rx, ry) lattice steps share points),
from a chain (ny = 1: a sequence, banded) to square grids (2-D blocks: sparse), with random
symmetric positive definite values on that pattern. Timed (minimum of `repeats`, after a
warm-up that compiles):

* dense: `jax.scipy.linalg.cho_factor` + `cho_solve` under jit (lineax's Cholesky) on n x n;
* banded: the block-tridiagonal scan of `linear.BandedCholesky` on random blocks (nb, bs);
* sparse: `sparse.SymbolicCholesky.solve` on the lattice patterns, its flops, fronts and
  COO entries from `solver_cost.supernodal_counts` (checked against SymbolicCholesky's own);
* assembly: the track-pair blocks W_a V^-1 W_b^T summed per image pair (segment sum), per
  pair and m^2 entry;
* pcg: one product with S in the form of `ReducedCameraSystem.mv` (gathers, unrolled 3-column
  products, segment sums) on random W, V^-1, U, per observation and column.

Writes benchmarks/results/linear-solver-costs-<label>.json (timings, the fitted constants and
the constants solver_cost.py holds, for comparison) and prints the fitted constants.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
M = 9  # camera-side columns per image (BAL: 6 pose + 3 intrinsics of its own group)


def _best(fn, repeats):
    """Minimum wall time (s) of fn() over `repeats` calls after one warm-up call."""
    import jax

    jax.block_until_ready(fn())
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return min(ts)


def lattice(nx: int, ny: int, rx: int, ry: int):
    """(n_c, img_cols (n, M), ip_a, ip_b): images on an nx x ny lattice, pairs within (rx, ry)."""
    n = nx * ny
    ix, iy = np.divmod(np.arange(n), ny)
    dx = np.abs(ix[:, None] - ix[None, :])
    dy = np.abs(iy[:, None] - iy[None, :])
    a, b = np.nonzero((dx <= rx) & (dy <= ry))
    keep = a < b
    img_cols = M * np.arange(n)[:, None] + np.arange(M)
    return M * n, img_cols, a[keep], b[keep]


def _spd_coo(n_c, img_cols, ip_a, ip_b, rng):
    """COO (rows, cols, vals) of an SPD matrix on the lattice pattern (diagonally dominant)."""
    ti, tj = np.tril_indices(M)
    r = np.concatenate([img_cols[:, ti].ravel(), img_cols[ip_a][:, :, None].repeat(M, 2).ravel()])
    c = np.concatenate([img_cols[:, tj].ravel(), img_cols[ip_b][:, None, :].repeat(M, 1).ravel()])
    v = rng.uniform(-1, 1, len(r))
    v[r == c] = 0.0
    diag = np.bincount(r, np.abs(v), n_c) + np.bincount(c, np.abs(v), n_c) + 1.0
    return (np.concatenate([r, np.arange(n_c)]), np.concatenate([c, np.arange(n_c)]),
            np.concatenate([v, diag]))


def time_dense(sizes, repeats):
    import jax
    import jax.numpy as jnp

    f = jax.jit(lambda A, b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(A), b))
    rows = []
    for n in sizes:
        X = np.random.default_rng(n).normal(size=(n, n))
        A, b = jnp.asarray(X @ X.T + n * np.eye(n)), jnp.ones(n)
        rows.append({"n": n, "flops": n ** 3 / 3, "seconds": _best(lambda: f(A, b), repeats)})
    return rows


def time_banded(shapes, repeats):
    import jax
    import jax.numpy as jnp

    tri = jax.scipy.linalg.solve_triangular

    @jax.jit
    def factor(D, B):  # the factorisation scan of linear.BandedCholesky
        def fac(Lsub, x):
            Dk, Bk = x
            Lkk = jnp.linalg.cholesky(Dk - Lsub @ Lsub.T, symmetrize_input=False)
            Lnext = tri(Lkk, Bk.T, lower=True).T
            return Lnext, (Lkk, Lnext)

        return jax.lax.scan(fac, jnp.zeros(D.shape[1:], D.dtype), (D, B))[1]

    rows = []
    for nb, bs in shapes:
        rng = np.random.default_rng(bs)
        D = jnp.asarray(np.broadcast_to(4.0 * bs * np.eye(bs), (nb, bs, bs)).copy())
        B = jnp.asarray(rng.uniform(-1, 1, (nb, bs, bs)))
        rows.append({"nb": nb, "bs": bs, "flops": nb * 7 / 3 * bs ** 3,
                     "seconds": _best(lambda: factor(D, B), repeats)})
    return rows


def time_sparse(lattices, repeats):
    from jaxcal.ba.solver_cost import supernodal_counts
    from jaxcal.ba.sparse import SymbolicCholesky

    rows = []
    for nx, ny, rx, ry in lattices:
        n_c, img_cols, ip_a, ip_b = lattice(nx, ny, rx, ry)
        r, c, v = _spd_coo(n_c, img_cols, ip_a, ip_b, np.random.default_rng(0))
        t0 = time.perf_counter()
        an = SymbolicCholesky(n_c, r, c)
        symbolic = time.perf_counter() - t0
        t0 = time.perf_counter()
        flops, fronts, nnz = supernodal_counts(n_c, img_cols, ip_a, ip_b)
        estimate = time.perf_counter() - t0
        b = np.ones(n_c)
        rows.append({"lattice": [nx, ny, rx, ry], "n_c": n_c, "n_ip": len(ip_a),
                     "entries": len(r), "flops": flops, "supernodes": fronts, "nnz": nnz,
                     "symbolic_flops": an.flops, "symbolic_supernodes": an.num_supernodes,
                     "symbolic_s": symbolic, "estimate_s": estimate,
                     "seconds": _best(lambda: an.solve(v, b), repeats)})
    return rows


def time_assembly(sizes, repeats):
    import jax
    import jax.numpy as jnp

    from jaxcal.ba import _kernels as K

    rows = []
    for n_pairs in sizes:
        rng = np.random.default_rng(n_pairs)
        n_obs, n_pt, n_ip = n_pairs // 4, n_pairs // 40, n_pairs // 200
        W = jnp.asarray(rng.normal(size=(n_obs, M, 3)))
        V = jnp.asarray(rng.normal(size=(n_pt, 3, 3)))
        a, c = (jnp.asarray(rng.integers(0, n_obs, n_pairs)) for _ in range(2))
        p = jnp.asarray(rng.integers(0, n_pt, n_pairs))
        seg = jnp.asarray(np.sort(rng.integers(0, n_ip, n_pairs)))

        @jax.jit
        def assemble(W, V, a, c, p, seg):
            def block(a, c, p):
                return K.outer_sum3(K.bmm(W[a], V[p]), W[c])
            return K.scan_segment_sum(block, (a, c, p), seg, n_ip, chunk=512, sorted_=True)

        rows.append({"n_pairs": n_pairs, "entries": n_pairs * M * M,
                     "seconds": _best(lambda: assemble(W, V, a, c, p, seg), repeats)})
    return rows


def time_matvec(sizes, repeats):
    import jax
    import jax.numpy as jnp

    from jaxcal.ba import _kernels as K

    rows = []
    for n_img, per_img in sizes:
        rng = np.random.default_rng(n_img)
        n_obs, n_pt, n_c = n_img * per_img, n_img * per_img // 10, M * n_img
        W = jnp.asarray(rng.normal(size=(n_obs, M, 3)))
        Vinv = jnp.asarray(rng.normal(size=(n_pt, 3, 3)))
        U = jnp.asarray(rng.normal(size=(n_img, M, M)))
        img = rng.integers(0, n_img, n_obs)
        obs_cols = jnp.asarray(M * img[:, None] + np.arange(M))
        obs_pt = jnp.asarray(rng.integers(0, n_pt, n_obs))
        img_cols = jnp.asarray(M * np.arange(n_img)[:, None] + np.arange(M))
        x = jnp.ones(n_c)

        @jax.jit
        def mv(x):  # the shape of ReducedCameraSystem.mv
            xe = K.ext(x)
            out = K.segsum(jnp.einsum("nij,nj->ni", U, xe[img_cols]).reshape(-1),
                           img_cols.reshape(-1), n_c)
            z = K.segsum(K.btv(W, xe[obs_cols]), obs_pt, n_pt)
            qz = jnp.einsum("pij,pj->pi", Vinv, z)
            back = K.bmv(W, qz[obs_pt])
            return out - K.segsum(back.reshape(-1), obs_cols.reshape(-1), n_c)

        rows.append({"n_img": n_img, "n_obs": n_obs, "columns": (n_obs + n_img * M) * M,
                     "seconds": _best(lambda: mv(x), repeats)})
    return rows


def fit(rows, features, key="seconds"):
    """Non-negative least squares of seconds on the feature columns, relative errors (each
    row weighted by 1 / its time, so small and large systems count alike)."""
    from scipy.optimize import nnls

    A = np.array([[r[f] for f in features] for r in rows], float)
    t = np.array([r[key] for r in rows], float)
    coef, _ = nnls(A / t[:, None], np.ones(len(t)))
    return {f: float(x) for f, x in zip(features, coef)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller systems, fewer repeats")
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal.ba import solver_cost as C

    q = args.quick
    repeats = 2 if q else 3
    dense = time_dense((400, 800, 1600) if q else (600, 1200, 2400, 3600), repeats)
    banded = time_banded(((50, 40), (50, 120), (20, 300)) if q else
                         ((100, 40), (100, 120), (50, 300), (20, 600)), repeats)
    lat = ((40, 1, 6, 0), (10, 10, 2, 1), (15, 15, 2, 1), (20, 20, 3, 1)) if q else (
        (200, 1, 6, 0), (20, 20, 2, 1), (30, 30, 2, 1), (25, 40, 3, 1), (25, 40, 4, 2))
    sparse = time_sparse(lat, repeats)
    assembly = time_assembly((100_000, 400_000) if q else (200_000, 800_000, 2_000_000), repeats)
    matvec = time_matvec(((100, 500), (400, 800)) if q else ((200, 800), (1000, 900)), repeats)

    for r in banded:
        r["blocks"] = r["nb"]
    fitted = {
        "DENSE_FLOPS_PER_S": 1.0 / fit(dense, ["flops"])["flops"],
        **{k: v for k, v in zip(("BANDED_FLOPS_PER_S", "BANDED_S_PER_BLOCK"),
                                fit(banded, ["flops", "blocks"]).values())},
        **{k: v for k, v in zip(("SPARSE_FLOPS_PER_S", "SPARSE_S_PER_SUPERNODE",
                                 "SPARSE_S_PER_ENTRY"),
                                fit(sparse, ["flops", "supernodes", "entries"]).values())},
        "ASSEMBLY_S_PER_PAIR_ENTRY": fit(assembly, ["entries"])["entries"],
        "PCG_S_PER_OBS_COLUMN": fit(matvec, ["columns"])["columns"],
    }
    for k in ("BANDED_FLOPS_PER_S", "SPARSE_FLOPS_PER_S"):  # a time per flop -> a rate
        fitted[k] = 1.0 / fitted[k] if fitted[k] > 0 else float("inf")
    out = {"benchmark": "linear_solver_costs", "date": datetime.datetime.now(
               datetime.timezone.utc).isoformat(timespec="seconds"),
           "command": "python -m benchmarks.linear_solver_costs" + (" --quick" if q else ""),
           "machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "device": str(jax.devices()[0]), "jax": jax.__version__},
           "dense": dense, "banded": banded, "sparse": sparse, "assembly": assembly,
           "pcg_matvec": matvec, "fitted": fitted,
           "in_solver_cost": {k: getattr(C, k) for k in fitted}}
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"linear-solver-costs-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    for k, v in fitted.items():
        print(f"{k} = {v:.3g}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
