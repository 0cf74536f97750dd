"""`analyze(problem, refine, gauge, options) -> Plan`: the host-side structure of a solve,
built once (numpy).

A `Plan` splits what shapes the compiled solve from what does not:
* `Structure` (hashable, static): sizes, the intrinsic columns in the solve, the track-pair
  and band structure of the reduced camera system, the linear solver. One compile serves
  every problem with the same Structure and SolveOptions.
* dynamic arrays: the index maps (`index`) and the free/fixed masks (`pose_mask`,
  `intr_mask`, `point_mask`). Free/fixed is data: every intrinsic column, image and point is
  an unknown of the compiled solve, and a held one has a zero Jacobian column, a unit
  diagonal and so a step of exactly zero; it comes back bitwise unchanged.

Camera-side unknowns, flat order: pose block i's (omega, t) at 6 i .. 6 i + 5, then
intrinsic group g's `k` columns at 6 n_img + k g ...; the dump column n_c stands for "no
unknown". `Plan.layout` (`jaxcal.model.blocks.ParameterLayout`) names those blocks: the
images, or a rig's sensors and frames (`pose_blocks`), or the ranges a problem declares in
`BundleProblem.pose_blocks` (a hand-eye X and Y, a turntable's axis), then the groups.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import get_model
from ..model.blocks import ParameterLayout
from .config import Gauge, Refine, SolveOptions
from .data import PlanIndex
from .gauge import GaugeMasks, gauge_masks
from .solver_cost import choose as choose_linear_solver
from .pose_blocks import PoseBlocks, image_poses, rig_poses

# Problems with at least CHUNKED_MIN_OBS observations linearise the reprojection term in
# chunks of OBS_CHUNK (`normal._reprojection_blocks`): the same blocks up to rounding, without the
# per-observation Jacobian temporaries that dominate a large solve's memory. Below it the
# whole-array form is kept, bit for bit as the golden results were recorded: the inexact
# (PCG) solves of those small problems amplify last-bit differences (a changed fusion
# reorders float operations) into visible differences of where they stop.
CHUNKED_MIN_OBS = 100_000
PAIR_CHUNK = 512  # track pairs per scan step of the Schur assembly (chosen in benchmarks/bal.py)
RESOLVED_SOLVERS = ("dense_cholesky", "banded_cholesky", "sparse_cholesky", "pcg")


@dataclasses.dataclass(frozen=True)
class Structure:
    """Everything about the problem that shapes the compiled solve (hashable)."""

    model: str
    intr_cols: tuple[int, ...]  # model parameter columns that are unknowns of the solve
    n_cam: int  # intrinsic groups
    n_img: int
    n_pt: int
    n_obs: int
    n_pairs: int  # track pairs (a != b) of observations of one point (index arrays: padded)
    n_ip: int  # image pairs (a <= b) sharing a point
    merged_blocks: bool  # every intrinsic group has exactly one image (BAL)
    linear_solver: str  # one of RESOLVED_SOLVERS
    band: int = 0  # block size of the block-tridiagonal Cholesky (banded_cholesky)
    # rig problems (jaxcal.model.rig_layout): n_img counts pose blocks (sensors, frames) and the
    # observations' images are n_view views, each with view_blocks (2) pose blocks
    n_view: int = 0  # 0: every image is its own pose block (n_view = n_img)
    view_blocks: int = 1
    # points on the camera side (sorted): those a point-point or camera-point term couples
    # (`terms.keeps_points`); few (scale-bar targets), so a static tuple
    kept_points: tuple[int, ...] = ()

    @property
    def k(self) -> int:
        return len(self.intr_cols)

    @property
    def views(self) -> int:
        """Rows of the index's img_cols: the images observations refer to."""
        return self.n_view or self.n_img

    @property
    def m(self) -> int:
        """Camera-side unknowns of one observation: its pose blocks (6 each), its group (k)."""
        return 6 * self.view_blocks + self.k

    @property
    def kept_col0(self) -> int:
        """First camera-side column of the kept points (after the poses and groups)."""
        return 6 * self.n_img + self.k * self.n_cam

    @property
    def n_c(self) -> int:
        return self.kept_col0 + 3 * len(self.kept_points)


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Structure, index arrays and masks of one solve (see module docstring)."""

    structure: Structure
    options: SolveOptions
    index: PlanIndex  # the index maps, numpy int32 (host)
    pose_mask: np.ndarray  # (n_img, 6) 1 free, 0 held (Refine and gauge)
    cov_pose_mask: np.ndarray  # (n_img, 6) the covariance's mask (always fixes a datum)
    intr_mask: np.ndarray  # (n_cam, k) 1 free, 0 held
    point_mask: np.ndarray  # (n_pt,) 1 free, 0 held
    gauge: GaugeMasks
    terms: tuple[str, ...]  # prior terms present: "gcp", "position", "intrinsic"
    refine: Refine | None = None  # what `analyze` was asked for (set by analyze)
    datum: Gauge | None = None
    fingerprint: str = ""  # the problem structure it was built for (`problem_fingerprint`)
    extra_terms: int = 0  # how many user terms it was built for
    layout: ParameterLayout | None = None  # the named parameter blocks (jaxcal.model.blocks)
    # predicted seconds per LM step of each linear-solver path (solver_cost.choose)
    linear_solver_estimates: dict = dataclasses.field(default_factory=dict)

    @property
    def image_free(self) -> np.ndarray:
        return np.any(self.pose_mask > 0, axis=1) | np.any(self.cov_pose_mask > 0, axis=1)


def solve_columns(model_name: str) -> tuple[int, ...]:
    """Model parameter columns that are unknowns of the solve: all but metadata (e.g.
    METASHAPE_FRAME's image size, which rides in the vector but is never refined)."""
    model = get_model(model_name)
    meta = set(getattr(model, "metadata_names", ()))
    return tuple(i for i, n in enumerate(model.param_names) if n not in meta)


def free_intrinsic_columns(model_name: str, refine: Refine) -> tuple[int, ...]:
    """Model parameter columns that `refine` frees (a subset of `solve_columns`)."""
    model = get_model(model_name)
    meta = set(getattr(model, "metadata_names", ()))
    if refine.intrinsics == "all":
        return solve_columns(model_name)
    if isinstance(refine.intrinsics, str):
        raise ValueError(f"Refine(intrinsics={refine.intrinsics!r}) must be 'all' or a tuple of "
                         f"parameter names from {list(model.param_names)}.")
    bad = [n for n in refine.intrinsics if n in meta]
    if bad:
        raise ValueError(f"Refine(intrinsics=...) names {bad}, which are fixed metadata of model "
                         f"{model.name!r} (image size), not parameters that can be refined.")
    return tuple(sorted({model.index(n) for n in refine.intrinsics}))


def _check_index_list(name, idx, n, what):
    for i in idx:
        if not 0 <= i < n:
            raise ValueError(f"Refine({name}=...) contains {i}, out of range: there are {n} {what}.")


def refine_masks(problem, refine: Refine):
    """(group_free (n_cam,), intr_mask (n_cam, k), image_free (n_img,), point_free (n_pt,))."""
    n_cam, n_img, n_pt = problem.num_cameras, problem.num_images, problem.num_points
    _check_index_list("fixed_cameras", refine.fixed_cameras, n_cam, "intrinsic groups")
    _check_index_list("fixed_images", refine.fixed_images, n_img, "images")
    _check_index_list("fixed_points", refine.fixed_points, n_pt, "points")
    cols = solve_columns(problem.model)
    free_cols = set(free_intrinsic_columns(problem.model, refine))
    group_free = np.ones(n_cam, bool)
    group_free[list(refine.fixed_cameras)] = False
    if not free_cols:
        group_free[:] = False
    intr_mask = group_free[:, None] & np.array([c in free_cols for c in cols])[None, :]
    image_free = np.full(n_img, bool(refine.poses))
    image_free[list(refine.fixed_images)] = False
    point_free = np.full(n_pt, bool(refine.points))
    point_free[list(refine.fixed_points)] = False
    return group_free, intr_mask, image_free, point_free


def analyze(problem, refine: Refine, gauge: Gauge, options: SolveOptions,
            extra_terms: bool | tuple = False) -> Plan:
    """The Plan of a solve (see module docstring), for `solve(problem, plan=...)` to reuse.
    Raises ValueError for unobserved free parameters and undefined datums, naming the
    parameter block (`Plan.layout`) or missing DOF. extra_terms: the user terms that will be
    added (`solve(terms=...)`; True: some, unknown here); they may couple any camera-side
    columns, which the band ordering (built from the tracks) does not know, so no band is
    used; the pose blocks and groups their `support` names count as observed (pose blocks
    of a rig, hand-eye or axis term that no image observation sees)."""
    host = _host_arrays(problem, refine)  # checks Refine's index lists first
    poses = (rig_poses if getattr(problem, "rig", None) is not None else image_poses)(
        problem, refine, gauge, options)
    plan = _analyze(problem, options, extra_terms, poses, host)
    n_terms = len(extra_terms) if isinstance(extra_terms, tuple) else int(bool(extra_terms))
    return dataclasses.replace(plan, refine=refine, datum=gauge,
                               fingerprint=problem_fingerprint(problem), extra_terms=n_terms)


def problem_fingerprint(problem) -> str:
    """A hash of what shapes a problem's plan: sizes, camera model, which image and point
    every observation belongs to, the image groups, the control points and which sigmas are
    finite (the masks and the datum follow from them). Values that the plan does not read
    (pixels, start values, the sigmas themselves) are left out, so a plan serves re-solves
    of one block with new observations, start values or weights."""
    import hashlib

    h = hashlib.sha1(str((problem.model, problem.num_cameras, problem.num_images,
                          problem.num_points, problem.num_observations)).encode())

    def add(a):
        if a is None:
            h.update(b"-")
            return
        a = np.ascontiguousarray(np.asarray(a))
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())

    add(problem.obs_image)
    add(problem.obs_point)
    add(problem.image_camera)
    add(problem.gcp_point)
    for sig in (problem.gcp_sigma, problem.position_prior_sigma):
        add(None if sig is None else np.isfinite(np.asarray(sig, float)))
    cov = problem.intrinsic_prior_cov
    add(None if cov is None else np.isfinite(np.diagonal(np.asarray(cov, float), 0, 1, 2)))
    rig = getattr(problem, "rig", None)
    add(None if rig is None else rig.view_blocks())
    names = getattr(problem, "pose_blocks", None)
    if names is not None:  # the layout's names (left out when absent: the hash is unchanged)
        h.update(repr(tuple((str(n), int(c)) for n, c in names)).encode())
    return h.hexdigest()


def check_plan(plan: Plan, problem, refine, gauge, options, terms: tuple) -> None:
    """ValueError unless `plan` (from `analyze`) fits `problem` and agrees with the refine,
    gauge and options passed beside it (None: take the plan's)."""
    if plan.fingerprint != problem_fingerprint(problem):
        raise ValueError("solve(plan=...): the plan was analysed for a problem of another "
                         "structure (observations, images, control or which sigmas are "
                         "finite differ); call ba.analyze(problem, ...) for this problem.")
    for name, given, planned in (("refine", refine, plan.refine), ("gauge", gauge, plan.datum),
                                 ("options", options, plan.options)):
        if given is not None and given != planned:
            raise ValueError(f"solve(plan=..., {name}=...): {name} differs from the plan's "
                             f"({planned!r}); leave it out or analyse again with it.")
    if len(terms) != plan.extra_terms:
        raise ValueError(f"solve(plan=..., terms=...): {len(terms)} extra term(s) given, the "
                         f"plan was analysed for {plan.extra_terms}; pass "
                         "analyze(..., extra_terms=terms).")


def _analyze(problem, options: SolveOptions, extra_terms, poses: PoseBlocks, host) -> Plan:
    """`analyze` on the problem's pose blocks (`pose_blocks.PoseBlocks`); host: `_host_arrays`."""
    n_cam, n_pt, n_obs = problem.num_cameras, problem.num_points, problem.num_observations
    cols, group_free, intr_mask, _, point_free, image_camera, obs_img, obs_pt = host
    k = len(cols)
    vb = poses.view_blocks
    n_blk = len(poses.free)
    kept = _kept_points(problem, options, extra_terms, poses, obs_pt)
    layout = ParameterLayout.build(poses.ranges, n_cam,
                                   [get_model(problem.model).param_names[c] for c in cols], n_pt,
                                   kept)

    # free parameters without any observation make the normal equations singular
    seen_blk = np.zeros(n_blk, bool)
    seen_blk[vb[np.bincount(obs_img, minlength=len(vb)) > 0].reshape(-1)] = True
    seen_grp = np.bincount(image_camera[obs_img], minlength=n_cam) > 0
    for term in extra_terms if isinstance(extra_terms, tuple) else ():
        blk_sup, grp_sup = term.support(n_blk, n_cam)
        seen_blk |= np.asarray(blk_sup, bool)
        seen_grp |= np.asarray(grp_sup, bool)
    bad = np.flatnonzero(poses.free & ~seen_blk)
    if bad.size:
        b = int(bad[0])
        raise ValueError(f"{layout.describe_pose(b)} has no observations, so its pose is "
                         f"undetermined (rank-deficient normal equations; {bad.size} such pose "
                         f"blocks). " + poses.hold_hint.format(b=b))
    _check_groups_seen(group_free, seen_grp)

    terms = []
    pos_ok = None
    gcp_ok = _usable_gcps(problem, point_free, terms)
    if problem.position_prior_xyz is not None:
        # the term is there even where every sigma is inf (no information): so problems with
        # and without positions share one compile; only finite ones count for the datum
        terms.append("position")
        sig = np.asarray(problem.position_prior_sigma, float)
        pos_ok = np.all(np.isfinite(sig) & (sig > 0), axis=1) & poses.position_free
    if problem.intrinsic_prior_mean is not None:
        terms.append("intrinsic")
    gm = gauge_masks(poses.gauge_proxy(problem), poses.gauge, options.method, poses.datum_free,
                     point_free, gcp_ok, pos_ok)
    held = poses.free[:, None] * poses.dof_free
    pose_mask, cov_pose_mask = gm.solve * held, gm.covariance * held

    n_c = layout.n_c
    img_cols = np.concatenate([6 * vb[:, j:j + 1] + np.arange(6) for j in range(vb.shape[1])]
                              + [6 * n_blk + k * image_camera[:, None] + np.arange(k)], axis=1)
    linear_solver = options.linear_solver
    if linear_solver != "pcg" or options.covariance:
        pair_a, pair_b, pair_ip, ip_a, ip_b = track_pairs(obs_pt, n_pt, obs_img)
    else:
        pair_a = pair_b = pair_ip = ip_a = ip_b = np.zeros(0, np.int64)
    extra_terms = bool(extra_terms)
    if linear_solver == "banded_cholesky" and extra_terms:
        raise ValueError("SolveOptions(linear_solver='banded_cholesky') cannot take "
                         "solve(terms=...): their couplings are outside the track band; use "
                         "'cholesky', 'sparse_cholesky' or 'pcg'.")
    n_pairs = len(pair_a)
    pair_a, pair_b, pair_ip = _pad_pairs(pair_a, pair_b, pair_ip, len(ip_a))
    band, band_perm = 0, np.zeros(0, np.int64)
    # the band ordering follows the tracks of images that are single blocks
    if (linear_solver in ("auto", "cholesky", "banded_cholesky") and n_c and not extra_terms
            and not poses.composed):
        band, band_perm = band_ordering(n_c, img_cols, ip_a, ip_b,
                                        always=linear_solver == "banded_cholesky")
    if linear_solver in ("cholesky", "banded_cholesky"):
        linear_solver = "banded_cholesky" if band else "dense_cholesky"
    # "auto": the path of least predicted cost on this structure (solver_cost); rigs and
    # kept points take neither the band nor PCG (rig=True leaves both out)
    linear_solver, estimates = choose_linear_solver(
        linear_solver, n_c=n_c, img_cols=img_cols, ip_a=ip_a if len(ip_a) or n_pairs else None,
        ip_b=ip_b, n_obs=n_obs, n_pairs=n_pairs, band=band, extra_terms=extra_terms,
        pcg_max_iterations=options.pcg_max_iterations, rig=poses.composed or bool(len(kept)))
    if linear_solver != "banded_cholesky":
        band, band_perm = 0, np.zeros(0, np.int64)
    merged = bool(k and not poses.composed and n_cam == n_blk
                  and np.array_equal(np.sort(image_camera), np.arange(n_blk)))

    index = _plan_index(obs_img, obs_pt, image_camera, img_cols, pair_a, pair_b, pair_ip,
                        ip_a, ip_b, band_perm, np.flatnonzero(np.isin(obs_pt, kept)))
    structure = Structure(model=problem.model, intr_cols=cols, n_cam=n_cam, n_img=n_blk,
                          n_pt=n_pt, n_obs=n_obs, n_pairs=n_pairs, n_ip=len(ip_a),
                          merged_blocks=merged, linear_solver=linear_solver, band=band,
                          n_view=len(vb) if poses.composed else 0, view_blocks=vb.shape[1],
                          kept_points=tuple(int(p) for p in kept))
    return Plan(structure=structure, options=options, index=index, pose_mask=pose_mask,
                cov_pose_mask=cov_pose_mask, intr_mask=intr_mask.astype(np.float64),
                point_mask=point_free.astype(np.float64), gauge=gm, terms=tuple(terms),
                layout=layout, linear_solver_estimates=estimates)


def _host_arrays(problem, refine: Refine):
    """(solve columns, group_free, intr_mask, image_free, point_free, image_camera, obs_img,
    obs_pt) of `problem` under `refine`, as host int64 index arrays."""
    i64 = lambda a: np.asarray(a, dtype=np.int64)  # noqa: E731
    return (solve_columns(problem.model), *refine_masks(problem, refine),
            i64(problem.image_camera), i64(problem.obs_image), i64(problem.obs_point))


def _usable_gcps(problem, point_free, terms: list):
    """GCPs that count for the datum (finite sigma on a free point), or None without GCPs;
    appends "gcp" to `terms` when the problem has any."""
    if problem.gcp_point is None or not len(problem.gcp_point):
        return None
    terms.append("gcp")
    ok = np.all(np.isfinite(np.asarray(problem.gcp_sigma, float)), axis=1)
    return ok & point_free[np.asarray(problem.gcp_point, dtype=np.int64)]


def _check_groups_seen(group_free, seen_grp):
    bad = np.flatnonzero(group_free & ~seen_grp)
    if bad.size:
        raise ValueError(f"intrinsic group {int(bad[0])} has no observations, so its intrinsics "
                         f"are undetermined. Hold it with Refine(fixed_cameras=({int(bad[0])},)).")


def _kept_points(problem, options: SolveOptions, extra_terms, poses: PoseBlocks,
                 obs_pt) -> np.ndarray:
    """The sorted point indices the extra terms keep on the camera side (`terms.keeps_points`),
    after refusing what the kept points cannot take yet (one line each)."""
    from .terms import declared_points

    terms = extra_terms if isinstance(extra_terms, tuple) else ()
    kept = np.unique(np.concatenate([np.zeros(0, np.int64)]
                                    + [declared_points(t) for t in terms]))
    if not kept.size:
        return kept
    bad = kept[(kept < 0) | (kept >= problem.num_points)]
    if bad.size:
        raise ValueError(f"a term's blocks() name point {int(bad[0])}; there are "
                         f"{problem.num_points} points.")
    why = ("a rig problem" if poses.composed else
           f"linear_solver={options.linear_solver!r}" if options.linear_solver in
           ("pcg", "banded_cholesky") else
           f"SolveOptions(devices={options.devices})" if options.devices > 1 else
           f"{problem.num_observations} observations (chunked from {CHUNKED_MIN_OBS})"
           if problem.num_observations >= CHUNKED_MIN_OBS else None)
    if why:
        raise ValueError(f"a term couples point {int(kept[0])} to another block (kept on the "
                         f"camera side), which {why} does not take yet; use "
                         "linear_solver='auto', 'cholesky' or 'sparse_cholesky' on one device.")
    seen = np.bincount(obs_pt, minlength=problem.num_points)[kept]
    if np.any(seen < 2):
        p = int(kept[np.argmax(seen < 2)])
        raise ValueError(f"point {p}, which a term couples to another block, has "
                         f"{int(seen[np.argmax(seen < 2)])} image observation(s); it needs 2 "
                         "rays to be determined.")
    return kept


def _plan_index(obs_img, obs_pt, image_camera, img_cols, pair_a, pair_b, pair_ip, ip_a, ip_b,
                band_perm, kept_obs) -> PlanIndex:
    """The plan's index maps (a `data.PlanIndex` of int32 host arrays); pair_a / pair_b /
    pair_ip already padded (`_pad_pairs`)."""
    i32 = lambda a: np.asarray(a, np.int32)  # noqa: E731
    return PlanIndex(obs_img=i32(obs_img), obs_pt=i32(obs_pt), obs_grp=i32(image_camera[obs_img]),
                obs_cols=i32(img_cols[obs_img]), img_cols=i32(img_cols), img_grp=i32(image_camera),
                pair_a=i32(pair_a), pair_b=i32(pair_b), pair_ip=i32(pair_ip),
                ip_a=i32(ip_a), ip_b=i32(ip_b),
                band_perm=i32(band_perm), kept_obs=i32(kept_obs))


def _pad_pairs(pair_a, pair_b, pair_ip, n_ip):
    """Track pairs padded in the plan to whole scan chunks of the Schur assembly (dump pairs
    (0, 0) into the dump image pair n_ip): else the scan pads, i.e. copies, all three arrays
    on every trial."""
    pad = (-len(pair_a)) % PAIR_CHUNK
    if not len(pair_a) or not pad:
        return pair_a, pair_b, pair_ip
    pair_a, pair_b = (np.concatenate([x, np.zeros(pad, x.dtype)]) for x in (pair_a, pair_b))
    return pair_a, pair_b, np.concatenate([pair_ip, np.full(pad, n_ip, pair_ip.dtype)])


def band_ordering(n_c, img_cols, ip_a, ip_b, always=False):
    """Reverse Cuthill-McKee order of the reduced camera matrix's sparsity (image pairs that
    share a point, plus each image's own columns). Returns (block size, permutation): with the
    columns in that order S is block tridiagonal in blocks of `block size`, so its Cholesky
    costs ~n bs^2 instead of n^3 / 3. (0, []) where that is not clearly cheaper (dense S),
    unless `always`."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    m = img_cols.shape[1]
    a = img_cols[ip_a][:, :, None].repeat(m, 2).reshape(-1)
    b = img_cols[ip_b][:, None, :].repeat(m, 1).reshape(-1)
    ii = img_cols[:, :, None].repeat(m, 2).reshape(-1)  # within-image (and its group's) columns
    jj = img_cols[:, None, :].repeat(m, 1).reshape(-1)
    r = np.concatenate([a, b, ii, np.arange(n_c)])
    c = np.concatenate([b, a, jj, np.arange(n_c)])
    keep = (r < n_c) & (c < n_c)
    pat = sp.coo_matrix((np.ones(int(keep.sum())), (r[keep], c[keep])), shape=(n_c, n_c)).tocsr()
    perm = np.asarray(reverse_cuthill_mckee(pat, symmetric_mode=True), np.int64)
    inv = np.empty(n_c, np.int64)
    inv[perm] = np.arange(n_c)
    bw = int(np.max(np.abs(inv[r[keep]] - inv[c[keep]])))
    bs = max(bw, 1)
    nb = -(-n_c // bs)
    if not always and (nb < 4 or 3.0 * nb * bs ** 3 > 0.25 * n_c ** 3 / 3.0):
        return 0, np.zeros(0, np.int64)
    return bs, perm


def track_pairs(obs_pt, n_pt, obs_img, chunk_pairs=1 << 22):
    """Pairs (a, b), a != b, of observations of the same point with image(a) <= image(b)
    (both orders when the images are equal), sorted by image pair; plus the unique image
    pairs: returns pair_a, pair_b (int32), pair_ip (index into the image pairs), ip_a, ip_b.
    The self terms (a, a) are summed per observation instead (`linear.ReducedCameraSystem`).
    Within an image pair the pairs keep the order (point, then position in the track).
    Built in chunks of points (at most ~chunk_pairs candidate pairs at a time) so the
    all-pairs candidates are never held at once (on large blocks they would dominate the
    analysis's peak memory)."""
    ok = np.flatnonzero(obs_pt < n_pt)
    order = ok[np.argsort(obs_pt[ok], kind="stable")]
    pts = obs_pt[order]
    z = np.zeros(0, np.int64)
    if len(order) == 0:
        return z, z, z, z, z
    _, start, count = np.unique(pts, return_index=True, return_counts=True)
    img = np.asarray(obs_img, np.int64)
    sq = count.astype(np.int64) ** 2
    csq = np.cumsum(sq)
    As, Bs = [], []
    lo = 0
    while lo < len(count):
        hi = int(np.searchsorted(csq, (csq[lo - 1] if lo else 0) + chunk_pairs, "right"))
        hi = max(hi, lo + 1)
        c, s, q = count[lo:hi], start[lo:hi], sq[lo:hi]
        total = int(q.sum())
        seg = np.repeat(np.arange(len(c)), q)
        within = np.arange(total) - np.repeat(np.cumsum(q) - q, q)
        L = c[seg]
        base = s[seg]
        a = order[base + within // L]
        b = order[base + within % L]
        keep = (img[a] <= img[b]) & (a != b)
        As.append(a[keep].astype(np.int32))
        Bs.append(b[keep].astype(np.int32))
        del seg, within, L, base, a, b, keep
        lo = hi
    a, b = np.concatenate(As), np.concatenate(Bs)
    del As, Bs
    if len(a) == 0:
        return z, z, z, z, z
    key = img[a] * (int(img.max()) + 1) + img[b]
    o = np.argsort(key, kind="stable")  # = lexsort((img[b], img[a])): stable, same order
    a, b, key = a[o], b[o], key[o]
    del o
    new = np.empty(len(key), bool)
    new[0] = True
    np.not_equal(key[1:], key[:-1], out=new[1:])
    first = np.flatnonzero(new)
    pair_ip = (np.cumsum(new) - 1).astype(np.int32)
    return a, b, pair_ip, img[a[first]], img[b[first]]
