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

Camera-side unknowns, flat order: image i's (omega, t) at 6 i .. 6 i + 5, then intrinsic
group g's `k` columns at 6 n_img + k g ...; the dump column n_c stands for "no unknown".
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import get_model
from .config import Gauge, Refine, SolveOptions
from .gauge import GaugeMasks, gauge_masks

# linear_solver="auto" without a narrow band: dense Cholesky up to this many camera-side
# unknowns, the host sparse Cholesky above (see analyze). Schur-Jacobi PCG is never chosen
# automatically: on the benchmark problems it is slower than a direct factorisation
# (python -m benchmarks.bal).
AUTO_DENSE_MAX = 3000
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
    def n_c(self) -> int:
        return 6 * self.n_img + self.k * self.n_cam


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Structure, index arrays and masks of one solve (see module docstring)."""

    structure: Structure
    options: SolveOptions
    index: dict  # name -> np int32 array (PlanIndex fields)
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
    Raises ValueError for unobserved free parameters and undefined datums, naming the image,
    group or missing DOF. extra_terms: the user terms that will be added (`solve(terms=...)`;
    True: some, unknown here); they may couple any camera-side columns, which the band
    ordering (built from the tracks) does not know, so no band is used; poses and groups
    their `support` names count as observed (pose blocks of a rig, hand-eye or axis term that
    no image observation sees)."""
    if getattr(problem, "rig", None) is not None:
        plan = _analyze_rig(problem, refine, gauge, options, extra_terms)
    else:
        plan = _analyze_images(problem, refine, gauge, options, extra_terms)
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


def _analyze_images(problem, refine: Refine, gauge: Gauge, options: SolveOptions,
                    extra_terms) -> Plan:
    """`analyze` for a problem whose pose blocks are its images."""
    n_cam, n_img, n_pt, n_obs = (problem.num_cameras, problem.num_images, problem.num_points,
                                 problem.num_observations)
    cols, group_free, intr_mask, image_free, point_free, image_camera, obs_img, obs_pt = (
        _host_arrays(problem, refine))
    k = len(cols)

    # free parameters without any observation make the normal equations singular
    seen_img = np.bincount(obs_img, minlength=n_img) > 0
    seen_grp = np.bincount(image_camera[obs_img], minlength=n_cam) > 0
    for term in extra_terms if isinstance(extra_terms, tuple) else ():
        img_sup, grp_sup = term.support(n_img, n_cam)
        seen_img |= np.asarray(img_sup, bool)
        seen_grp |= np.asarray(grp_sup, bool)
    bad = np.flatnonzero(image_free & ~seen_img)
    if bad.size:
        raise ValueError(f"image {int(bad[0])} has no observations, so its pose is undetermined "
                         f"(rank-deficient normal equations; {bad.size} such images). Hold it "
                         f"with Refine(fixed_images=({int(bad[0])},)) or remove it.")
    _check_groups_seen(group_free, seen_grp)

    terms = []
    pos_ok = None
    gcp_ok = _usable_gcps(problem, point_free, terms)
    if problem.position_prior_xyz is not None:
        # the term is there even where every sigma is inf (no information): so problems with
        # and without positions share one compile; only finite ones count for the datum
        terms.append("position")
        sig = np.asarray(problem.position_prior_sigma, float)
        pos_ok = np.all(np.isfinite(sig) & (sig > 0), axis=1) & image_free
    if problem.intrinsic_prior_mean is not None:
        terms.append("intrinsic")
    gm = gauge_masks(problem, gauge, options.method, image_free, point_free, gcp_ok, pos_ok)
    dof_free = np.ones((n_img, 6))
    for i, d in refine.fixed_pose_dofs:
        if not (0 <= i < n_img and 0 <= d < 6):
            raise ValueError(f"Refine(fixed_pose_dofs=...) contains ({i}, {d}), out of range: "
                             f"there are {n_img} images and DOFs 0-5 (omega xyz, t xyz).")
        dof_free[i, d] = 0.0
    pose_mask = gm.solve * image_free[:, None] * dof_free
    cov_pose_mask = gm.covariance * image_free[:, None] * dof_free

    n_c = 6 * n_img + k * n_cam
    img_cols = np.concatenate([6 * np.arange(n_img)[:, None] + np.arange(6),
                               6 * n_img + k * image_camera[:, None] + np.arange(k)], axis=1)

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
    if linear_solver in ("auto", "cholesky", "banded_cholesky") and n_c and not extra_terms:
        band, band_perm = band_ordering(n_c, img_cols, ip_a, ip_b,
                                        always=linear_solver == "banded_cholesky")
    if linear_solver == "auto":
        # from benchmarks/bal.py: banded where the camera graph has a narrow band
        # (sequences); else dense up to AUTO_DENSE_MAX unknowns and the host supernodal
        # Cholesky above, where the dense factorisation's cubic cost dominates
        linear_solver = ("banded_cholesky" if band else
                         "dense_cholesky" if n_c <= AUTO_DENSE_MAX else "sparse_cholesky")
    elif linear_solver in ("cholesky", "banded_cholesky"):
        linear_solver = "banded_cholesky" if band else "dense_cholesky"
    merged = bool(k and n_cam == n_img and np.array_equal(np.sort(image_camera), np.arange(n_img)))

    index = _plan_index(obs_img, obs_pt, image_camera, img_cols, pair_a, pair_b, pair_ip,
                        ip_a, ip_b, band_perm)
    structure = Structure(model=problem.model, intr_cols=cols, n_cam=n_cam, n_img=n_img,
                          n_pt=n_pt, n_obs=n_obs, n_pairs=n_pairs, n_ip=len(ip_a),
                          merged_blocks=merged, linear_solver=linear_solver, band=band)
    return Plan(structure=structure, options=options, index=index, pose_mask=pose_mask,
                cov_pose_mask=cov_pose_mask, intr_mask=intr_mask.astype(np.float64),
                point_mask=point_free.astype(np.float64), gauge=gm, terms=tuple(terms))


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


def _plan_index(obs_img, obs_pt, image_camera, img_cols, pair_a, pair_b, pair_ip, ip_a, ip_b,
                band_perm) -> dict:
    """The plan's index maps (data.PlanIndex's fields) as int32 host arrays; pair_a / pair_b
    / pair_ip already padded (`_pad_pairs`)."""
    i32 = lambda a: np.asarray(a, np.int32)  # noqa: E731
    return dict(obs_img=i32(obs_img), obs_pt=i32(obs_pt), obs_grp=i32(image_camera[obs_img]),
                obs_cols=i32(img_cols[obs_img]), img_cols=i32(img_cols), img_grp=i32(image_camera),
                pair_a=i32(pair_a), pair_b=i32(pair_b), pair_ip=i32(pair_ip),
                pair_pt=i32(obs_pt[pair_a]), ip_a=i32(ip_a), ip_b=i32(ip_b),
                band_perm=i32(band_perm))


def _pad_pairs(pair_a, pair_b, pair_ip, n_ip):
    """Track pairs padded in the plan to whole scan chunks of the Schur assembly (dump pairs
    (0, 0) into the dump image pair n_ip): else the scan pads, i.e. copies, all three arrays
    on every trial."""
    pad = (-len(pair_a)) % PAIR_CHUNK
    if not len(pair_a) or not pad:
        return pair_a, pair_b, pair_ip
    pair_a, pair_b = (np.concatenate([x, np.zeros(pad, x.dtype)]) for x in (pair_a, pair_b))
    return pair_a, pair_b, np.concatenate([pair_ip, np.full(pad, n_ip, pair_ip.dtype)])


def _analyze_rig(problem, refine: Refine, gauge: Gauge, options: SolveOptions,
                 extra_terms) -> Plan:
    """`analyze` for a rig problem (`jaxcal.model.rig_layout`): pose blocks are the sensors
    (0..S-1) and the frames (S..S+F-1); image i is a view with columns (its frame's pose,
    its sensor's pose, its group's intrinsics). Reference sensors and sensors with
    sensor_free False are held. Position priors are on each image's composed projection
    centre (`terms.RigCameraPositionPrior`). Gauges: controlled (GCPs, fixed points),
    first_pose_and_scale(image, scale_image), which holds image's frame and one translation
    component of scale_image's frame (COLMAP's TWO_CAMS_FROM_WORLD on frames), or free (the
    covariance's datum on those frames; scale_image in image's frame: the next frame)."""
    import types

    rig = problem.rig
    n_cam, n_img, n_pt = problem.num_cameras, problem.num_images, problem.num_points
    S, F = rig.num_sensors, rig.num_frames
    n_blk = S + F
    if refine.fixed_images or refine.fixed_pose_dofs:
        raise ValueError("Refine(fixed_images=..., fixed_pose_dofs=...) address images; a rig "
                         "problem's poses are its sensors and frames: hold a sensor with "
                         "RigLayout.sensor_free, or all poses with Refine(poses=False).")
    if options.linear_solver in ("pcg", "banded_cholesky"):
        raise ValueError(f"SolveOptions(linear_solver={options.linear_solver!r}) does not take "
                         "rig problems; use 'auto', 'cholesky' or 'sparse_cholesky'.")
    if options.devices > 1:
        raise ValueError("SolveOptions(devices > 1) does not take rig problems yet.")
    if gauge.kind not in ("controlled", "first_pose_and_scale", "free"):
        raise ValueError(f"Gauge.{gauge.kind}() does not take rig problems; use "
                         "Gauge.first_pose_and_scale(image, scale_image), Gauge.free() or "
                         "Gauge.controlled().")
    cols, group_free, intr_mask, _, point_free, image_camera, obs_img, obs_pt = (
        _host_arrays(problem, refine))
    k = len(cols)
    sensor_free = np.asarray(rig.sensor_free, bool) & ~np.asarray(rig.sensor_is_ref, bool)
    block_free = np.concatenate([sensor_free, np.ones(F, bool)]) & bool(refine.poses)
    vb = rig.view_blocks()
    seen_view = np.bincount(obs_img, minlength=n_img) > 0
    seen_blk = np.zeros(n_blk, bool)
    seen_blk[vb[seen_view].reshape(-1)] = True
    for term in extra_terms if isinstance(extra_terms, tuple) else ():
        seen_blk |= np.asarray(term.support(n_blk, n_cam)[0], bool)
    bad = np.flatnonzero(block_free & ~seen_blk)
    if bad.size:
        b = int(bad[0])
        what = f"sensor {b}" if b < S else f"frame {b - S}"
        raise ValueError(f"rig {what} has no observations, so its pose is undetermined; hold "
                         "it (RigLayout.sensor_free) or remove the frame's images.")
    seen_grp = np.bincount(image_camera[obs_img], minlength=n_cam) > 0
    _check_groups_seen(group_free, seen_grp)
    terms = []
    gcp_ok = _usable_gcps(problem, point_free, terms)
    pos_ok = None
    if problem.position_prior_xyz is not None:
        # per image (its composed projection centre); the frame it moves must be free
        terms.append("position")
        sig = np.asarray(problem.position_prior_sigma, float)
        pos_ok = np.all(np.isfinite(sig) & (sig > 0), axis=1) & block_free[vb[:, 0]]
    if problem.intrinsic_prior_mean is not None:
        terms.append("intrinsic")
    qb, tb = rig.block_poses()
    proxy = types.SimpleNamespace(num_images=n_blk, quat_wxyz=qb, translation=tb,
                                  points=problem.points, gcp_xyz=problem.gcp_xyz,
                                  position_prior_xyz=problem.position_prior_xyz)
    g = gauge
    if gauge.kind in ("first_pose_and_scale", "free"):
        for name, i in (("image", gauge.image), ("scale_image", gauge.scale_image)):
            if not 0 <= int(i) < n_img:
                raise ValueError(f"Gauge({name}={i}) must be an image in 0..{n_img - 1}.")
        b0, b1 = (S + int(rig.image_frame[int(i)]) for i in (gauge.image, gauge.scale_image))
        if b0 == b1 and gauge.kind == "free" and F > 1:
            # the free gauge's images only name the covariance's datum: the next frame
            b1 = S + (int(rig.image_frame[int(gauge.image)]) + 1) % F
        if b0 == b1:
            raise ValueError(f"Gauge: images {gauge.image} and {gauge.scale_image} are in the same "
                             "rig frame; pick a scale_image in another frame.")
        g = dataclasses.replace(gauge, image=b0, scale_image=b1)
    # sensors are never datum (their poses are rig-relative): only held frames count
    gauge_free = block_free | (np.arange(n_blk) < S)
    gm = gauge_masks(proxy, g, options.method, gauge_free, point_free, gcp_ok, pos_ok)
    pose_mask = gm.solve * block_free[:, None]
    cov_pose_mask = gm.covariance * block_free[:, None]

    img_cols = np.concatenate([6 * vb[:, :1] + np.arange(6), 6 * vb[:, 1:] + np.arange(6),
                               6 * n_blk + k * image_camera[:, None] + np.arange(k)], axis=1)
    n_c = 6 * n_blk + k * n_cam
    pair_a, pair_b, pair_ip, ip_a, ip_b = track_pairs(obs_pt, n_pt, obs_img)
    n_pairs = len(pair_a)
    pair_a, pair_b, pair_ip = _pad_pairs(pair_a, pair_b, pair_ip, len(ip_a))
    linear_solver = options.linear_solver
    if linear_solver == "auto":
        linear_solver = "dense_cholesky" if n_c <= AUTO_DENSE_MAX else "sparse_cholesky"
    elif linear_solver == "cholesky":
        linear_solver = "dense_cholesky"
    index = _plan_index(obs_img, obs_pt, image_camera, img_cols, pair_a, pair_b, pair_ip,
                        ip_a, ip_b, np.zeros(0, np.int32))
    structure = Structure(model=problem.model, intr_cols=cols, n_cam=n_cam, n_img=n_blk,
                          n_pt=n_pt, n_obs=problem.num_observations, n_pairs=n_pairs,
                          n_ip=len(ip_a), merged_blocks=False, linear_solver=linear_solver,
                          n_view=n_img, view_blocks=2)
    return Plan(structure=structure, options=options, index=index, pose_mask=pose_mask,
                cov_pose_mask=cov_pose_mask, intr_mask=intr_mask.astype(np.float64),
                point_mask=point_free.astype(np.float64), gauge=gm, terms=tuple(terms))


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
