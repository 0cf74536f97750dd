"""Host-side structure of a solve: which parameters are free, index maps, gauge analysis.

Everything here is numpy, computed once per problem structure. `Static` is hashable and
shapes the compiled solve; the index arrays travel as ordinary (dynamic) arrays so the
compiled function holds no large constants (persistent-cache friendly).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import get_model
from .config import Gauge, Refine, SolveOptions

# Matrices up to this many camera-side unknowns use dense Cholesky under linear_solver="auto".
# Measured (benchmarks/bal.py, 2-core CPU): Cholesky 8 s vs Schur-Jacobi PCG 111 s at 2250
# unknowns (synthetic-250), Cholesky 196 s at 9000 (synthetic-1000, 4.4 GB peak): PCG only
# pays where the dense matrix (8 n^2 bytes, 1.15 GB at 12000) stops fitting comfortably.
AUTO_CHOLESKY_MAX = 12000
PAIR_CHUNK = 512  # track pairs per scan step of the Schur assembly (measured: 512 is ~10 % faster than 2048)


@dataclasses.dataclass(frozen=True)
class Static:
    """Everything that shapes the compiled solve (hashable)."""

    model: str
    num_params: int
    intr_cols: tuple[int, ...]
    n_cam: int
    n_img: int
    n_pt: int
    n_obs: int
    n_fc: int  # free intrinsic groups
    n_fi: int  # free images
    n_fp: int  # free points
    n_gcp: int
    n_pairs: int
    n_ip: int  # image pairs (a <= b) sharing a free point
    has_pos_prior: bool
    has_intr_prior: bool
    merged_blocks: bool  # each free intrinsic group belongs to exactly one free image
    method: str
    loss: str
    loss_scale: float
    max_steps: int
    ftol: float
    xtol: float
    gtol: float
    linear_solver: str  # "cholesky" | "pcg"
    pcg_max_iter: int
    pcg_eta: float
    initial_radius: float
    verbose: bool
    covariance: bool
    band: int = 0  # block size of the block-tridiagonal Cholesky (0: dense Cholesky)

    @property
    def k(self) -> int:
        return len(self.intr_cols)

    @property
    def m(self) -> int:
        return 6 + self.k

    @property
    def n_c(self) -> int:
        return 6 * self.n_fi + self.k * self.n_fc


def free_intrinsic_columns(model_name: str, refine: Refine) -> tuple[int, ...]:
    model = get_model(model_name)
    meta = set(getattr(model, "metadata_names", ()))
    if refine.intrinsics == "all":
        # metadata (e.g. METASHAPE_FRAME width/height) ride in the vector but are never refined
        return tuple(i for i, n in enumerate(model.param_names) if n not in meta)
    if isinstance(refine.intrinsics, str):
        raise ValueError(f"Refine(intrinsics={refine.intrinsics!r}) must be 'all' or a tuple of "
                         f"parameter names from {list(model.param_names)}.")
    bad = [n for n in refine.intrinsics if n in meta]
    if bad:
        raise ValueError(f"Refine(intrinsics=...) names {bad}, which are fixed metadata of model "
                         f"{model.name!r} (image size), not parameters that can be refined.")
    cols = sorted({model.index(n) for n in refine.intrinsics})
    return tuple(cols)


def _check_index_list(name, idx, n, what):
    for i in idx:
        if not 0 <= i < n:
            raise ValueError(f"Refine({name}=...) contains {i}, out of range: there are {n} {what}.")


@dataclasses.dataclass
class Layout:
    """Static plus the host index arrays (see make_layout)."""

    static: Static
    free_groups: np.ndarray
    free_images: np.ndarray
    free_points: np.ndarray
    index: dict  # name -> np array (travels as dynamic arrays)
    pose_mask: np.ndarray  # (n_fi, 6) 1 free, 0 held (gauge)
    cov_pose_mask: np.ndarray  # (n_fi, 6) pose mask used for the covariance (fixes a gauge)
    similarity_to_initial: bool  # inner constraints: map the solution to minimum norm
    gauge_dof_removed: int  # gauge DOF left in the unknowns (7 for Gauge.free, else 0)


def _gauge_rank(problem, refine_fixed_images, fixed_point_mask, gcp_ok, pos_ok, centres):
    """Rank (0..7) of the similarity transformations' action on the constrained quantities."""
    rows = []

    def point_rows(X):
        # dX = t + omega x X + s X  for generators (t, omega, s)
        for x in X:
            A = np.zeros((3, 7))
            A[:, :3] = np.eye(3)
            A[:, 3:6] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
            A[:, 6] = x
            rows.append(A)

    pts = np.asarray(problem.points, float)
    if fixed_point_mask.any():
        point_rows(pts[fixed_point_mask])
    if gcp_ok is not None and gcp_ok.any():
        point_rows(np.asarray(problem.gcp_xyz, float)[gcp_ok])
    if pos_ok is not None and pos_ok.any():
        point_rows(np.asarray(problem.position_prior_xyz, float)[pos_ok])
    for i in refine_fixed_images:
        point_rows(centres[i:i + 1])
        A = np.zeros((3, 7))
        A[:, 3:6] = np.eye(3)
        rows.append(A)
    if not rows:
        return 0, np.eye(7)
    A = np.concatenate(rows)
    # normalise columns so the rank test is unit-free
    scale = np.linalg.norm(A, axis=0)
    A = A / np.where(scale > 0, scale, 1.0)
    sv = np.linalg.svd(A, compute_uv=True)
    s, vt = sv[1], sv[2]
    tol = max(A.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0) * 1e6
    rank = int(np.sum(s > tol))
    null = vt[rank:].T if rank < 7 else np.zeros((7, 0))
    return rank, null


def _describe_null(null) -> str:
    names = ["translation X", "translation Y", "translation Z", "rotation about X",
             "rotation about Y", "rotation about Z", "scale"]
    missing = [names[j] for j in range(7) if np.linalg.norm(null[j]) > 1e-6]
    return ", ".join(missing)


def make_layout(problem, refine: Refine, gauge: Gauge, options: SolveOptions) -> Layout:
    model = get_model(problem.model)
    if options.method not in ("lm", "gn"):
        raise ValueError(f"SolveOptions(method={options.method!r}) is not implemented by the Schur "
                         "solver yet; use 'lm' (Levenberg-Marquardt) or 'gn' (Gauss-Newton).")
    n_cam, n_img, n_pt, n_obs = (problem.num_cameras, problem.num_images, problem.num_points,
                                 problem.num_observations)
    cols = free_intrinsic_columns(problem.model, refine)
    _check_index_list("fixed_cameras", refine.fixed_cameras, n_cam, "intrinsic groups")
    _check_index_list("fixed_images", refine.fixed_images, n_img, "images")
    _check_index_list("fixed_points", refine.fixed_points, n_pt, "points")

    image_camera = np.asarray(problem.image_camera, dtype=np.int64)
    obs_img = np.asarray(problem.obs_image, dtype=np.int64)
    obs_pt = np.asarray(problem.obs_point, dtype=np.int64)

    group_free = np.ones(n_cam, bool)
    group_free[list(refine.fixed_cameras)] = False
    if not cols:
        group_free[:] = False
    image_free = np.full(n_img, bool(refine.poses))
    image_free[list(refine.fixed_images)] = False
    point_free = np.full(n_pt, bool(refine.points))
    point_free[list(refine.fixed_points)] = False

    # parameters without any observation make the normal equations singular: refuse early
    seen_img = np.bincount(obs_img, minlength=n_img) > 0
    bad = np.flatnonzero(image_free & ~seen_img)
    if bad.size:
        raise ValueError(f"image {int(bad[0])} has no observations, so its pose is undetermined "
                         f"(rank-deficient normal equations; {bad.size} such images). Hold it "
                         f"with Refine(fixed_images=({int(bad[0])},)) or remove it.")
    seen_grp = np.bincount(image_camera[obs_img], minlength=n_cam) > 0
    bad = np.flatnonzero(group_free & ~seen_grp)
    if bad.size:
        raise ValueError(f"intrinsic group {int(bad[0])} has no observations, so its intrinsics "
                         f"are undetermined. Hold it with Refine(fixed_cameras=({int(bad[0])},)).")
    R = _quat_to_matrix_np(np.asarray(problem.quat_wxyz, float))
    centres = -np.einsum("nji,nj->ni", R, np.asarray(problem.translation, float))

    gcp_ok = None
    if problem.gcp_point is not None and len(problem.gcp_point):
        gcp_ok = np.all(np.isfinite(np.asarray(problem.gcp_sigma, float)), axis=1)
        gcp_ok &= point_free[np.asarray(problem.gcp_point, dtype=np.int64)]
    pos_ok = None
    if problem.position_prior_xyz is not None:
        sig = np.asarray(problem.position_prior_sigma, float)
        pos_ok = np.all(np.isfinite(sig) & (sig > 0), axis=1) & image_free

    pose_mask_full = np.ones((n_img, 6))
    cov_pose_mask_full = np.ones((n_img, 6))
    similarity = False
    dof_removed = 0
    if gauge.kind not in ("controlled", "first_pose_and_scale", "inner", "free"):
        raise ValueError(f"Gauge(kind={gauge.kind!r}) must be controlled, first_pose_and_scale, "
                         "inner or free.")
    if gauge.kind == "controlled":
        fixed_imgs = [i for i in range(n_img) if not image_free[i]]
        rank, null = _gauge_rank(problem, fixed_imgs, ~point_free, gcp_ok, pos_ok, centres)
        if rank < 7:
            n_g = int(gcp_ok.sum()) if gcp_ok is not None else 0
            n_p = int(pos_ok.sum()) if pos_ok is not None else 0
            raise ValueError(
                "Gauge.controlled(): the datum is undefined; the constraints leave "
                f"{7 - rank} of 7 similarity DOF free ({_describe_null(null)}). Found {n_g} "
                f"usable GCPs (free points with finite gcp_sigma), {n_p} camera-position priors, "
                f"{int((~point_free).sum())} fixed points, {len(fixed_imgs)} fixed images. "
                "Add >= 3 non-collinear GCPs or position priors (BundleProblem.gcp_* / "
                "position_prior_*), fix known points, or choose Gauge.first_pose_and_scale() / "
                "Gauge.inner() for a free network."
            )
    else:
        img0, img1 = int(gauge.image), int(gauge.scale_image)
        if not (0 <= img0 < n_img and 0 <= img1 < n_img) or img0 == img1:
            raise ValueError(f"Gauge(image={img0}, scale_image={img1}) must be two different images "
                             f"in 0..{n_img - 1}.")
        if gauge.kind in ("first_pose_and_scale", "inner"):
            # first pose held; scale held by the translation component of `scale_image` that
            # moves most under a scale change about the first centre (dt/ds = t_s + R_s C_0).
            mask = pose_mask_full if gauge.kind == "first_pose_and_scale" else None
            for target in ([mask] if mask is not None else []) + [cov_pose_mask_full]:
                target[img0] = 0.0
                dts = np.asarray(problem.translation[img1], float) + R[img1] @ centres[img0]
                if np.linalg.norm(dts) == 0:
                    raise ValueError(f"Gauge: images {img0} and {img1} share a projection centre; "
                                     "pick another scale_image.")
                target[img1, 3 + int(np.argmax(np.abs(dts)))] = 0.0
            similarity = gauge.kind == "inner"
            if gauge.kind == "inner":
                pose_mask_full = cov_pose_mask_full.copy()
        else:  # free: damping handles the gauge (LM only); covariance fixes first pose + scale
            if options.method == "gn":
                raise ValueError("Gauge.free() leaves the normal equations singular; Gauss-Newton "
                                 "(SolveOptions(method='gn')) needs Gauge.controlled(), "
                                 "first_pose_and_scale() or inner().")
            cov_pose_mask_full[img0] = 0.0
            dts = np.asarray(problem.translation[img1], float) + R[img1] @ centres[img0]
            cov_pose_mask_full[img1, 3 + int(np.argmax(np.abs(dts)))] = 0.0
            dof_removed = 7
    if gauge.kind == "controlled":
        cov_pose_mask_full = pose_mask_full.copy()

    free_groups = np.flatnonzero(group_free)
    free_images = np.flatnonzero(image_free)
    free_points = np.flatnonzero(point_free)
    n_fc, n_fi, n_fp = len(free_groups), len(free_images), len(free_points)
    k = len(cols)
    slot_g = np.full(n_cam, n_fc)
    slot_g[free_groups] = np.arange(n_fc)
    slot_i = np.full(n_img, n_fi)
    slot_i[free_images] = np.arange(n_fi)
    slot_p = np.full(n_pt, n_fp)
    slot_p[free_points] = np.arange(n_fp)

    obs_grp = image_camera[obs_img]
    obs_fi = slot_i[obs_img]
    obs_fc = slot_g[obs_grp]
    obs_fp = slot_p[obs_pt]
    n_c = 6 * n_fi + k * n_fc
    pose_cols = np.where(obs_fi[:, None] < n_fi, 6 * obs_fi[:, None] + np.arange(6), n_c)
    intr_cols = np.where(obs_fc[:, None] < n_fc, 6 * n_fi + k * obs_fc[:, None] + np.arange(k), n_c)
    obs_cols = np.concatenate([pose_cols, intr_cols], axis=1).astype(np.int32)

    # point-track pairs (a, b) of observations of the same free point, sorted by image pair
    linear_solver = options.linear_solver
    if linear_solver == "auto":
        linear_solver = "cholesky" if n_c <= AUTO_CHOLESKY_MAX else "pcg"
    if linear_solver == "cholesky" or options.covariance:
        pair_a, pair_b, pair_ip, ip_a, ip_b = _track_pairs(obs_fp, n_fp, obs_img)
    else:
        pair_a = pair_b = pair_ip = ip_a = ip_b = np.zeros(0, np.int64)
    n_ip = len(ip_a)
    n_pairs = len(pair_a)
    img_slot = slot_i
    img_grp_slot = slot_g[image_camera]
    img_cols = np.concatenate([
        np.where(img_slot[:, None] < n_fi, 6 * img_slot[:, None] + np.arange(6), n_c),
        np.where(img_grp_slot[:, None] < n_fc, 6 * n_fi + k * img_grp_slot[:, None] + np.arange(k),
                 n_c)], axis=1).astype(np.int32)

    merged = False
    if n_fc == n_fi and n_fi > 0:
        gi = image_camera[free_images]
        merged = bool(np.all(group_free[gi]) and len(np.unique(gi)) == n_fi
                      and np.all(np.isin(free_groups, gi))
                      and not np.any(group_free[image_camera[~image_free]]))
    img_group_slot = slot_g[image_camera[free_images]] if merged else np.zeros(n_fi, np.int64)

    band, band_perm = 0, np.zeros(0, np.int64)
    if linear_solver == "cholesky" and n_c:
        band, band_perm = _band_ordering(n_c, img_cols, ip_a, ip_b)
    n_gcp = 0
    index = dict(band_perm=band_perm.astype(np.int32),
        obs_img=obs_img.astype(np.int32), obs_pt=obs_pt.astype(np.int32),
        obs_grp=obs_grp.astype(np.int32), obs_fi=obs_fi.astype(np.int32),
        obs_fc=obs_fc.astype(np.int32), obs_fp=obs_fp.astype(np.int32), obs_cols=obs_cols,
        free_groups=free_groups.astype(np.int32), free_images=free_images.astype(np.int32),
        free_points=free_points.astype(np.int32), pair_a=pair_a.astype(np.int32),
        pair_b=pair_b.astype(np.int32), pair_ip=pair_ip.astype(np.int32),
        ip_a=ip_a.astype(np.int32), ip_b=ip_b.astype(np.int32), img_cols=img_cols,
        img_fi=slot_i.astype(np.int32), img_fc=slot_g[image_camera].astype(np.int32),
        img_group_slot=img_group_slot.astype(np.int32),
    )
    if problem.gcp_point is not None and len(problem.gcp_point):
        n_gcp = len(problem.gcp_point)
        gp = np.asarray(problem.gcp_point, dtype=np.int64)
        index["gcp_point"] = gp.astype(np.int32)
        index["gcp_fp"] = slot_p[gp].astype(np.int32)
    has_pos = problem.position_prior_xyz is not None and bool(pos_ok.any())
    has_intr_prior = problem.intrinsic_prior_mean is not None and n_fc > 0

    static = Static(
        model=problem.model, num_params=model.num_params, intr_cols=cols, n_cam=n_cam,
        n_img=n_img, n_pt=n_pt, n_obs=n_obs, n_fc=n_fc, n_fi=n_fi, n_fp=n_fp, n_gcp=n_gcp,
        n_pairs=n_pairs, n_ip=n_ip, has_pos_prior=has_pos, has_intr_prior=has_intr_prior,
        merged_blocks=merged, method=options.method, loss=options.loss,
        loss_scale=float(options.loss_scale_px), max_steps=int(options.max_steps),
        ftol=float(options.ftol), xtol=float(options.xtol), gtol=float(options.gtol),
        linear_solver=linear_solver, pcg_max_iter=int(getattr(options, "pcg_max_iterations", 500)),
        pcg_eta=float(getattr(options, "pcg_eta", 0.1)),
        initial_radius=float(getattr(options, "initial_radius", 1e4)),
        verbose=bool(options.verbose), covariance=bool(options.covariance), band=band,
    )
    return Layout(static, free_groups, free_images, free_points, index,
                  pose_mask_full[free_images], cov_pose_mask_full[free_images], similarity,
                  dof_removed)


def _band_ordering(n_c, img_cols, ip_a, ip_b, always=False):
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


def _track_pairs(obs_fp, n_fp, obs_img):
    """Pairs (a, b), a != b, of observations of the same free point with image(a) <=
    image(b) (both orders when the images are equal), sorted by image pair; plus the unique
    image pairs: returns pair_a, pair_b, pair_ip (index into the image pairs), ip_a, ip_b.
    The self terms (a, a) are summed per observation instead (`_schur.schur_matrix`)."""
    ok = np.flatnonzero(obs_fp < n_fp)
    order = ok[np.argsort(obs_fp[ok], kind="stable")]
    pts = obs_fp[order]
    z = np.zeros(0, np.int64)
    if len(order) == 0:
        return z, z, z, z, z
    _, start, count = np.unique(pts, return_index=True, return_counts=True)
    sq = count * count
    total = int(sq.sum())
    seg = np.repeat(np.arange(len(count)), sq)
    within = np.arange(total) - np.repeat(np.cumsum(sq) - sq, sq)
    L = count[seg]
    a = order[start[seg] + within // L]
    b = order[start[seg] + within % L]
    keep = (obs_img[a] <= obs_img[b]) & (a != b)
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return z, z, z, z, z
    o = np.lexsort((obs_img[b], obs_img[a]))
    a, b = a[o], b[o]
    key = obs_img[a].astype(np.int64) * (int(obs_img.max()) + 1) + obs_img[b]
    uniq, first, pair_ip = np.unique(key, return_index=True, return_inverse=True)
    return a, b, pair_ip.reshape(-1), obs_img[a[first]], obs_img[b[first]]


def _quat_to_matrix_np(q):
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
