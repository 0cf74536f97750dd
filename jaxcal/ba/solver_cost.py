"""`choose(requested, ...) -> (linear solver, estimates)`: the reduced camera system's
factorisation picked by its predicted cost per LM step, from the plan's symbolic structure
alone (numpy, no values, nothing compiled).

Each path's cost is a count of the work it does on this pattern times a rate:

* dense_cholesky: n_c^3 / 3 flops at DENSE_FLOPS_PER_S;
* banded_cholesky: per block of the band (nb blocks of bs columns) one Cholesky, one
  triangular solve and one symmetric update, 7/3 bs^3 flops at BANDED_FLOPS_PER_S, plus
  BANDED_S_PER_BLOCK for the scan step and BANDED_S_PER_CALL per step (S permuted into the
  band's blocks and the scan's fixed cost, which timing the factorisation alone misses);
* sparse_cholesky: the flops of the supernodal factor in its fill-reducing order (the same
  minimum degree, elimination tree and relaxed amalgamation as `sparse.SymbolicCholesky`, run
  on the graph of the pattern's supervariables: one node per pose block and intrinsic group,
  so it costs a few milliseconds even on thousands of images) at SPARSE_FLOPS_PER_S, plus
  SPARSE_S_PER_SUPERNODE per front (Python-level BLAS calls and extend-adds) and
  SPARSE_S_PER_ENTRY per COO entry of S (the host transfer and the scatter into the panels);
* pcg: its expected iterations, each a product with S: a pass over the observations' W
  blocks and the images' U blocks (PCG_S_PER_OBS_COLUMN per observation and camera-side
  column). Schur-Jacobi preconditioning leaves S's low-frequency modes (a block bending
  across its extent) to the iteration, so the count grows with the camera graph's diameter
  (hops between images that share points): PCG_ITERATIONS_PER_HOP per hop, at least
  PCG_MIN_ITERATIONS; where the image pairs are not known, PCG_ITERATIONS.

The three direct paths also assemble S from the track pairs (ASSEMBLY_S_PER_PAIR_ENTRY per
pair and m^2 entry); pcg never forms S. Work common to every path (residuals, Jacobians, the
point blocks) is left out: the estimates rank the paths, they do not predict a step's time.

The rate constants are measured by `python -m benchmarks.linear_solver_costs` (it times
each factorisation on generated reduced systems and fits them); PCG_ITERATIONS is a count
at the default forcing (eta 0.1) with the Schur-Jacobi preconditioner, not a fit.
"""

from __future__ import annotations

import numpy as np

# fitted by python -m benchmarks.linear_solver_costs (float64 CPU; the fit and the timings
# are in its results JSON); PCG_ITERATIONS: the mean count per trial (linear.PCG_DEBUG) of a
# pcg solve of a benchmarks/uav_grid.py block, larger blocks take more
DENSE_FLOPS_PER_S = 3.9e10
BANDED_FLOPS_PER_S = 3.3e10
BANDED_S_PER_BLOCK = 1.1e-5
SPARSE_FLOPS_PER_S = 2.3e10
SPARSE_S_PER_SUPERNODE = 3.6e-5
SPARSE_S_PER_ENTRY = 0.0
ASSEMBLY_S_PER_PAIR_ENTRY = 1.1e-9
PCG_S_PER_OBS_COLUMN = 3.0e-9
PCG_ITERATIONS = 60
# fitted by python -m benchmarks.pcg_iterations: the mean count per solve over the first LM
# steps against the camera graph's diameter, on generated UAV grids and corridors (eta 0.1,
# Schur-Jacobi); early steps are damped hard and take few, so a short run undercounts
PCG_ITERATIONS_PER_HOP = 9.2
PCG_MIN_ITERATIONS = 20
# the per-step costs the factorisations' flops leave out, fitted end to end by
# python -m benchmarks.linear_solver_overheads: the sparse path's fixed cost per call (host
# callback, COO sums, the fronts' Python work) and the dense path's per entry of S (assembly)
SPARSE_S_PER_CALL = 1.1e-2
DENSE_S_PER_ENTRY = 2.9e-9
# fitted by python -m benchmarks.linear_solver_overheads --banded-from <uav_shapes --converge
# results>: the banded path's per-step time beyond its estimate, over the sparse path's
BANDED_S_PER_CALL = 1.5e-2

PATHS = ("dense_cholesky", "banded_cholesky", "sparse_cholesky", "pcg")


def dense_seconds(n_c: int) -> float:
    """Predicted dense Cholesky time (s) of an n_c x n_c system: n_c^3 / 3 flops, plus the
    assembly of its n_c^2 entries."""
    return n_c ** 3 / 3.0 / DENSE_FLOPS_PER_S + n_c ** 2 * DENSE_S_PER_ENTRY


def banded_seconds(n_c: int, bs: int) -> float:
    """Predicted block-tridiagonal Cholesky time (s): ceil(n_c / bs) blocks of bs columns."""
    nb = -(-n_c // bs)
    return (BANDED_S_PER_CALL
            + nb * (7.0 / 3.0 * bs ** 3 / BANDED_FLOPS_PER_S + BANDED_S_PER_BLOCK))


def sparse_seconds(flops: float, num_supernodes: int, num_entries: int) -> float:
    """Predicted host supernodal Cholesky time (s) from its factor's flops, its number of
    fronts and the COO entries of S (`supernodal_counts`)."""
    return (SPARSE_S_PER_CALL + flops / SPARSE_FLOPS_PER_S
            + num_supernodes * SPARSE_S_PER_SUPERNODE + num_entries * SPARSE_S_PER_ENTRY)


def pcg_seconds(n_obs: int, n_img: int, m: int, iterations: int) -> float:
    """Predicted Schur-Jacobi PCG time (s): `iterations` products with S through W and V."""
    return iterations * (n_obs + n_img * m) * m * PCG_S_PER_OBS_COLUMN


def graph_diameter(n_img: int, ip_a: np.ndarray, ip_b: np.ndarray) -> int:
    """Hops across the camera graph (images joined where they share a point): the largest
    eccentricity of a double breadth-first sweep (exact on paths and trees, a lower bound in
    general), over the largest connected part."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    if n_img < 2 or not len(ip_a):
        return 0
    g = coo_matrix((np.ones(len(ip_a)), (ip_a, ip_b)), shape=(n_img, n_img)).tocsr()
    far = 0
    for _ in range(2):
        d = shortest_path(g, directed=False, unweighted=True, indices=far)
        reach = np.isfinite(d)
        far = int(np.argmax(np.where(reach, d, -1)))
    return int(d[far])


def pcg_iterations(n_img: int, ip_a, ip_b, cap: int) -> int:
    """Expected PCG iterations per LM step (module docstring), at most `cap`."""
    if ip_a is None:
        return min(PCG_ITERATIONS, cap)
    hops = graph_diameter(n_img, ip_a, ip_b)
    return int(min(cap, max(PCG_MIN_ITERATIONS, round(PCG_ITERATIONS_PER_HOP * hops))))


def _column_nodes(n_c, img_cols):
    """Column -> node (columns of the same images: a pose block, an intrinsic group, or both
    where a group has one image), by two random 64-bit hashes of the rows each column is in.
    Returns (node of each column, columns per node)."""
    rows, m = img_cols.shape
    rng = np.random.default_rng(0x5EED)
    cols = img_cols.reshape(-1)
    ok = cols < n_c
    h = np.zeros((2, n_c), np.uint64)
    for j in range(2):
        w = rng.integers(0, 2 ** 63, rows, dtype=np.uint64)
        np.add.at(h[j], cols[ok], np.repeat(w, m)[ok])
    _, node = np.unique(h.T, axis=0, return_inverse=True)
    node = node.reshape(-1)
    return node, np.bincount(node)


def supernodal_counts(n_c: int, img_cols: np.ndarray, ip_a: np.ndarray,
                      ip_b: np.ndarray) -> tuple[float, int, int]:
    """(flops, supernodes, nnz) of the supernodal Cholesky of S's pattern (each image's
    columns together, plus the image pairs that share a point) in the ordering
    `sparse.SymbolicCholesky` uses, computed on the node graph (module docstring)."""
    from .ordering import amalgamate as _amalgamate, elimination_tree as _elimination_tree
    from .ordering import minimum_degree as _minimum_degree, postorder as _postorder

    node, size = _column_nodes(n_c, img_cols)
    nn = len(size)
    ext = np.concatenate([node, [-1]])  # the dump column n_c: no node
    rn = ext[np.minimum(img_cols, n_c)]
    # a row's columns are runs of whole nodes in the same layout for every row
    first = np.concatenate([[True], np.any(rn[:, 1:] != rn[:, :-1], axis=0)])
    rn = rn[:, first]
    q = rn.shape[1]
    ea = np.concatenate([rn[:, :, None].repeat(q, 2).reshape(-1),
                         rn[ip_a][:, :, None].repeat(q, 2).reshape(-1)])
    eb = np.concatenate([rn[:, None, :].repeat(q, 1).reshape(-1),
                         rn[ip_b][:, None, :].repeat(q, 1).reshape(-1)])
    keep = (ea >= 0) & (eb >= 0) & (ea != eb)
    key = np.unique(np.minimum(ea[keep], eb[keep]) * nn + np.maximum(ea[keep], eb[keep]))
    a, b = key // nn, key % nn
    na = np.concatenate([a, b])
    o = np.argsort(na, kind="stable")
    na, nb = na[o], np.concatenate([b, a])[o]
    split = np.searchsorted(na, np.arange(nn + 1))
    adj = [nb[split[i]:split[i + 1]] for i in range(nn)]

    # as SymbolicCholesky.__init__: order, tree, postorder, amalgamated supernodes
    order = _minimum_degree(adj, size)
    parent, struct = _elimination_tree(adj, order, nn)
    post = _postorder(order, parent, nn)
    ppos = np.empty(nn, np.int64)
    ppos[post] = np.arange(nn)
    ssize = size[post]
    nstruct = np.array([len(struct[v]) for v in post])
    rcount = np.array([int(size[list(struct[v])].sum()) if struct[v] else 0 for v in post])
    par_p = np.where(parent[post] >= 0, ppos[np.maximum(parent[post], 0)], -1)
    sfirst, slast, _ = _amalgamate(ssize, nstruct, rcount, par_p, nn)
    start = np.concatenate([[0], np.cumsum(ssize)])
    ns = (start[slast + 1] - start[sfirst]).astype(float)
    nr = rcount[slast].astype(float)
    flops = float(np.sum(ns ** 3 / 3 + nr * ns ** 2 + nr ** 2 * ns))
    return flops, len(sfirst), int(np.sum(ns * (ns + 1) / 2 + ns * nr))


def estimates(*, n_c: int, img_cols: np.ndarray, ip_a: np.ndarray | None,
              ip_b: np.ndarray | None, n_obs: int, n_pairs: int, band: int = 0,
              extra_terms: bool = False, rig: bool = False,
              pcg_max_iterations: int = 500, want_sparse: bool = False) -> dict[str, float]:
    """Predicted seconds per LM step of every path the plan would accept (module
    docstring): banded only where `band` (block size, from `plan.band_ordering`) is set and
    no extra terms couple columns outside it; neither banded nor pcg for rigs; sparse (and
    banded) only when the image pairs are known (ip_a, ip_b not None), and sparse only where
    its floor is below the others' estimates or `want_sparse`. Times in seconds."""
    n_img, m = img_cols.shape
    assembly = n_pairs * m * m * ASSEMBLY_S_PER_PAIR_ENTRY
    out = {"dense_cholesky": dense_seconds(n_c) + assembly}
    if band and not extra_terms and not rig and ip_a is not None:
        out["banded_cholesky"] = banded_seconds(n_c, band) + assembly
    if not rig:
        out["pcg"] = pcg_seconds(n_obs, n_img, m,
                                 pcg_iterations(n_img, ip_a, ip_b, pcg_max_iterations))
    if ip_a is not None and n_c:
        entries = n_img * m * (m + 1) // 2 + len(ip_a) * m * m + n_c
        # the ordering (a Python loop over the nodes) only where sparse can win: its floor
        # (one front, no flops) below every other path's estimate, or where it was asked for
        floor = sparse_seconds(0.0, 1, entries) + assembly
        if want_sparse or floor < min(out.values()):
            flops, fronts, _ = supernodal_counts(n_c, img_cols, ip_a, ip_b)
            out["sparse_cholesky"] = sparse_seconds(flops, fronts, entries) + assembly
    return out


def choose(requested: str, **structure) -> tuple[str, dict[str, float]]:
    """(resolved linear solver, estimates): "auto" resolves to the path of least predicted
    cost; any resolved name in `PATHS` is returned as requested. The estimates
    ({path: seconds per LM step}, see `estimates`, which takes `structure`) are computed
    either way, for the report."""
    est = estimates(**structure, want_sparse=requested == "sparse_cholesky")
    if requested == "auto":
        return min(est, key=est.__getitem__), est
    if requested not in PATHS:
        raise ValueError(f"choose({requested!r}): expected 'auto' or one of {PATHS}.")
    return requested, est
