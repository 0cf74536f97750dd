"""`solve`: the self-calibrating bundle adjustment (optimistix + Schur complement), and
`make_core`: its pure, jit- and vmap-able core for Monte Carlo.

Cost (Ceres convention): 0.5 * sum rho(|r_k / sigma_k|^2) over reprojection residuals (px)
plus 0.5 * |prior residual|^2 for GCPs, camera-position priors and intrinsic priors.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._memory import trim_heap
from .._x64 import require_x64
from ..camera import get_model
from ..geometry import so3
from . import _schur
from ._layout import Layout, Static, make_layout
from .config import Gauge, Refine, SolveOptions
from .problem import BundleProblem

COV_DENSE_MAX = 6000  # camera-side unknowns up to which the posterior covariance is dense


class SolveError(RuntimeError):
    """Raised by solve(..., throw=True) when the solve did not converge."""


# -------------------------------------------------------------------------------- values


def _values(layout: Layout, problem: BundleProblem, obs_inlier=None) -> dict:
    st = layout.static
    f = lambda a: np.asarray(a, dtype=np.float64)  # noqa: E731
    q = f(problem.quat_wxyz)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    sigma = f(problem.obs_sigma_px) if problem.obs_sigma_px is not None else np.ones(st.n_obs)
    w = 1.0 / sigma
    if obs_inlier is not None:
        w = np.where(obs_inlier, w, 0.0)
    v = dict(intrinsics=f(problem.intrinsics), quat_wxyz=q, translation=f(problem.translation),
             points=f(problem.points), obs_pixels=f(problem.obs_pixels), obs_weight=w,
             pose_mask=f(layout.pose_mask), cov_pose_mask=f(layout.cov_pose_mask))
    if st.n_gcp:
        v["gcp_xyz"] = f(problem.gcp_xyz)
        gs = f(problem.gcp_sigma)
        v["gcp_weight"] = np.where(np.isfinite(gs) & (gs > 0), 1.0 / np.where(gs > 0, gs, 1.0), 0.0)
    if st.has_pos_prior:
        v["pos_xyz"] = np.nan_to_num(f(problem.position_prior_xyz))
        ps = f(problem.position_prior_sigma)
        ok = np.all(np.isfinite(ps) & (ps > 0), axis=1, keepdims=True)
        v["pos_weight"] = np.where(ok, 1.0 / np.where(ok, ps, 1.0), 0.0)
    if st.has_intr_prior:
        cols = np.asarray(st.intr_cols)
        mean = f(problem.intrinsic_prior_mean)
        cov = f(problem.intrinsic_prior_cov)
        L = []
        for g in layout.free_groups:
            c = cov[g][np.ix_(cols, cols)]
            try:
                info = np.linalg.inv(c)
                L.append(np.linalg.cholesky(info).T)  # L^T L = info
            except np.linalg.LinAlgError:
                raise ValueError(f"BundleProblem.intrinsic_prior_cov[{g}] restricted to the free "
                                 f"parameters {cols.tolist()} is not positive definite.") from None
        v["intr_prior_mean"] = mean
        v["intr_prior_sqrt_info"] = np.asarray(L).reshape(st.n_fc, st.k, st.k)
    v.update(layout.index)
    return {k: jnp.asarray(a) for k, a in v.items()}


# ---------------------------------------------------------------------- compiled functions


def _finalize(st: Static, y, v):
    intr, R, t, X = _schur.unpack(st, y, v)
    q = v["quat_wxyz"]
    if "rot" in y:
        fi = v["free_images"]
        qn = so3.quat_multiply(so3.quat_from_axis_angle(y["rot"]), q[fi])
        q = q.at[fi].set(qn / jnp.linalg.norm(qn, axis=-1, keepdims=True))
    return dict(intrinsics=intr, quat_wxyz=q, translation=t, points=X)


def _covariance(st: Static, y, v, cost):
    """Posterior covariance sigma0^2 S^-1 of the camera-side unknowns (undamped, through the
    Schur complement), with the covariance gauge mask."""
    stc = dataclasses.replace(st, linear_solver="cholesky")
    b = _schur.normal_blocks(stc, y, v, v["cov_pose_mask"])
    Vinv = _schur.inv3(b["V"])
    S = _schur.schur_matrix(stc, b, v, jnp.zeros((), cost.dtype), Vinv)
    L = jnp.linalg.cholesky(S)
    eye = jnp.eye(st.n_c, dtype=cost.dtype)
    Sinv = jax.scipy.linalg.cho_solve((L, True), eye)
    Sinv = Sinv * b["cmask"][:, None] * b["cmask"][None, :]
    return dict(camera_cov_unscaled=Sinv, W=b["W"], Vinv=Vinv, active=b["active"],
                cmask=b["cmask"], pd=jnp.all(jnp.isfinite(L)))


def _redundancy(st: Static, v, active_pts, cmask):
    n_res = 2.0 * jnp.sum(v["obs_weight"] > 0)
    if st.n_gcp:
        n_res = n_res + jnp.sum(v["gcp_weight"] > 0)
    if st.has_pos_prior:
        n_res = n_res + jnp.sum(v["pos_weight"] > 0)
    if st.has_intr_prior:
        n_res = n_res + st.k * st.n_fc
    n_unk = jnp.sum(cmask) + 3.0 * jnp.sum(active_pts)
    return n_res - n_unk


def _core_fn(st: Static, gauge_free_dof: int, v):
    out = _schur.run_solve(st, v)
    out.update(_finalize(st, out["y"], v))
    if st.covariance and st.n_c:
        cov = _covariance(st, out["y"], v, out["final_cost"])
        # the covariance mask holds a gauge for every datum kind (Gauge.free included), so
        # its free columns are exactly the estimable unknowns
        red = _redundancy(st, v, cov["active"], cov["cmask"])
        sigma0_sq = 2.0 * out["final_cost"] / jnp.maximum(red, 1.0)
        out.update(cov)
        out["redundancy"] = red
        out["sigma0"] = jnp.sqrt(sigma0_sq)
        ni = 6 * st.n_fi
        out["intrinsics_cov"] = sigma0_sq * cov["camera_cov_unscaled"][ni:, ni:]
    return out


_jitted_core = jax.jit(_core_fn, static_argnums=(0, 1))
_COMPILED: dict = {}


def _shape_key(v):
    return tuple((k, a.shape, str(a.dtype)) for k, a in sorted(v.items()))


def _run_compiled(st, gauge_free_dof, v):
    """Run the core, compiling once per (static, shapes); returns (out, compile_s, solve_s)."""
    key = (st, gauge_free_dof, _shape_key(v))
    compile_s = 0.0
    if key not in _COMPILED:
        t0 = time.perf_counter()
        _COMPILED[key] = _jitted_core.lower(st, gauge_free_dof, v).compile()
        compile_s = time.perf_counter() - t0
    trim_heap()  # the compiler's (and the layout's) freed heap, before the solve's buffers
    t0 = time.perf_counter()
    out = jax.block_until_ready(_COMPILED[key](v))
    return out, compile_s, time.perf_counter() - t0


# -------------------------------------------------------------------------------- results


@dataclasses.dataclass
class Summary:
    """Outcome of a solve. Costs are 0.5 * sum of squared weighted (robustified) residuals."""

    method: str
    initial_cost: float
    final_cost: float
    rms_px: float
    iterations: int
    accepted_steps: int
    termination: str
    termination_message: str
    compile_time_s: float
    solve_time_s: float
    sigma0: float | None
    num_outliers_rejected: int
    num_invalid: int
    num_cameras: int
    num_images: int
    num_points: int
    num_observations: int
    linear_solver: str

    @property
    def success(self) -> bool:
        return self.termination == "converged"

    def brief(self) -> str:
        return (f"{self.method.upper()}: {self.iterations} steps, cost {self.initial_cost:.6e} -> "
                f"{self.final_cost:.6e}, rms {self.rms_px:.4f} px, {self.termination} "
                f"({self.termination_message})")

    def full(self) -> str:
        lines = [self.brief()]
        for f in dataclasses.fields(self):
            lines.append(f"  {f.name}: {getattr(self, f.name)}")
        return "\n".join(lines)


@dataclasses.dataclass
class BundleResult:
    """Adjusted problem, summary and diagnostics (see BA_API.md)."""

    problem: BundleProblem
    summary: Summary
    intrinsics_report: list | None
    per_image: dict
    check_points: dict | None
    _cov: dict | None = dataclasses.field(default=None, repr=False)
    _layout: Layout | None = dataclasses.field(default=None, repr=False)

    @property
    def state(self) -> BundleProblem:
        return self.problem

    def camera_covariance(self) -> dict:
        """Posterior covariance of the free camera-side unknowns: dict(cov (n_c, n_c), labels).
        Order: per free image (omega_x, omega_y, omega_z, t_x, t_y, t_z) -- omega is a left
        rotation increment in rad -- then per free intrinsic group the free intrinsics."""
        if self._cov is None:
            raise ValueError("No covariance: solve with SolveOptions(covariance=True).")
        lay = self._layout
        model = get_model(self.problem.model)
        labels = []
        for i in lay.free_images:
            labels += [f"image{i}.{n}" for n in ("wx", "wy", "wz", "tx", "ty", "tz")]
        for g in lay.free_groups:
            labels += [f"camera{g}.{model.param_names[c]}" for c in lay.static.intr_cols]
        return dict(cov=self._cov["sigma0_sq"] * self._cov["camera_cov_unscaled"], labels=labels)

    def point_covariance(self, idx) -> np.ndarray:
        """(len(idx), 3, 3) posterior covariance of points idx (free points; fixed -> zeros):
        V^-1 + V^-1 W^T Sigma_c W V^-1, times sigma0^2."""
        if self._cov is None:
            raise ValueError("No covariance: solve with SolveOptions(covariance=True).")
        lay = self._layout
        c = self._cov
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        slot = np.full(lay.static.n_pt, -1)
        slot[lay.free_points] = np.arange(len(lay.free_points))
        cols = lay.index["obs_cols"]
        obs_pt = lay.index["obs_pt"]
        Sc = np.pad(c["camera_cov_unscaled"], ((0, 1), (0, 1)))
        out = np.zeros((len(idx), 3, 3))
        for j, p in enumerate(idx):
            s = slot[p]
            if s < 0:
                continue
            Vi = c["Vinv"][s]
            obs = np.flatnonzero(obs_pt == p)
            Wp = c["W"][obs]  # (n, m, 3)
            cc = cols[obs]
            M = np.zeros((3, 3))
            for a in range(len(obs)):
                for b in range(len(obs)):
                    M += Wp[a].T @ Sc[np.ix_(cc[a], cc[b])] @ Wp[b]
            out[j] = c["sigma0_sq"] * (Vi + Vi @ M @ Vi)
        return out

    def report(self) -> dict:
        """JSON-able dict (what report.json holds)."""
        s = self.summary
        d = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
        d["per_image"] = {k: np.asarray(v).tolist() for k, v in self.per_image.items()}
        d["intrinsics"] = self.intrinsics_report
        d["check_points"] = None if self.check_points is None else {
            k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
            for k, v in self.check_points.items()}
        return _jsonable(d)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _termination(out, st: Static):
    result = int(out["result"])
    reason = int(out["reason"])
    if result == 7:  # nonlinear_max_steps_reached
        return "max_steps", _schur.REASON_MESSAGES[_schur.REASON_RUNNING]
    if result == 9 or reason == _schur.REASON_NONFINITE or not np.isfinite(float(out["final_cost"])):
        return "nonfinite", _schur.REASON_MESSAGES[_schur.REASON_NONFINITE]
    if result != 0:
        return "failed", f"optimistix result code {result}"
    if st.method == "gn" and float(out["final_cost"]) > float(out["initial_cost"]) * (1 + 1e-9):
        return "diverged", "Gauss-Newton increased the cost"
    return _schur.REASON_NAMES.get(reason, "converged"), _schur.REASON_MESSAGES.get(reason, "")


# ---------------------------------------------------------------------------------- solve


class Core:
    """Pure solve core for a fixed problem structure: `core(values) -> dict` (jit/vmap-able).

    `values = core.values(problem)` is a dict of arrays (intrinsics, quat_wxyz, translation,
    points, obs_pixels, obs_weight = inlier / sigma_px, gcp_xyz, gcp_weight, pos_xyz,
    pos_weight, ..., plus the index arrays). Batch the float leaves for `jax.vmap(core)`
    (index arrays can stay unbatched via `core.in_axes(batched_keys)`). The output holds
    intrinsics, quat_wxyz, translation, points, initial_cost, final_cost, num_steps,
    num_accepted, result (optimistix code, 0 = success), reason (termination code, see
    `Core.REASONS`), and with covariance on: intrinsics_cov ((n_fc k) x (n_fc k), sigma0^2
    included, free groups in order, free columns in order), sigma0, redundancy.
    """

    REASONS = _schur.REASON_NAMES

    def __init__(self, layout: Layout):
        self.layout = layout
        self.static = layout.static

    def values(self, problem: BundleProblem) -> dict:
        return _values(self.layout, problem)

    def in_axes(self, batched=("intrinsics", "quat_wxyz", "translation", "points", "obs_pixels")):
        """in_axes dict for jax.vmap(core, in_axes=(core.in_axes(...),))."""
        keys = _values_keys(self.layout)
        return {k: (0 if k in batched else None) for k in keys}

    def __call__(self, values: dict) -> dict:
        return _jitted_core(self.static, self.layout.gauge_dof_removed, values)


def _values_keys(layout):
    st = layout.static
    keys = ["intrinsics", "quat_wxyz", "translation", "points", "obs_pixels", "obs_weight",
            "pose_mask", "cov_pose_mask"] + list(layout.index)
    if st.n_gcp:
        keys += ["gcp_xyz", "gcp_weight"]
    if st.has_pos_prior:
        keys += ["pos_xyz", "pos_weight"]
    if st.has_intr_prior:
        keys += ["intr_prior_mean", "intr_prior_sqrt_info"]
    return keys


def make_core(problem: BundleProblem, refine: Refine = Refine(), gauge: Gauge | None = None,
              options: SolveOptions = SolveOptions()) -> Core:
    """Build the pure solve core for `problem`'s structure (see `Core`)."""
    require_x64()
    if gauge is None:
        raise ValueError("make_core(gauge=...) is required: state the datum (Gauge.controlled(), "
                         "Gauge.first_pose_and_scale(), Gauge.inner() or Gauge.free()).")
    problem.validate()
    return Core(make_layout(problem, refine, gauge, options))


def solve(problem: BundleProblem, refine: Refine = Refine(), gauge: Gauge | None = None,
          options: SolveOptions = SolveOptions(), throw: bool = True) -> BundleResult:
    """Self-calibrating bundle adjustment.

    Args:
        problem: the data and initial values (see BundleProblem).
        refine: which parameters are free; fixed ones come back bitwise unchanged.
        gauge: the datum (required): Gauge.controlled() (GCPs / position priors / fixed
            points or images), Gauge.first_pose_and_scale(), Gauge.inner(), Gauge.free().
        options: method, loss, tolerances, linear solver, outlier rejection, covariance.
        throw: raise SolveError unless the termination is "converged".
    Returns:
        BundleResult (problem, summary, intrinsics_report, per_image, check_points, report()).
    Raises:
        ValueError: bad input or undefined datum. SolveError: failed solve with throw=True.
    """
    require_x64()
    if gauge is None:
        raise ValueError("solve(gauge=...) is required: state the datum (Gauge.controlled(), "
                         "Gauge.first_pose_and_scale(), Gauge.inner() or Gauge.free()).")
    problem.validate()
    layout = make_layout(problem, refine, gauge, options)
    st = layout.static
    if st.covariance and st.n_c > COV_DENSE_MAX:
        warnings.warn(f"covariance skipped: {st.n_c} camera-side unknowns exceed the dense "
                      f"limit {COV_DENSE_MAX}", RuntimeWarning, stacklevel=2)
        st = dataclasses.replace(st, covariance=False)
        layout = dataclasses.replace(layout, static=st)
    inlier = np.ones(st.n_obs, bool)
    cur = problem
    compile_s = solve_s = 0.0
    steps = accepted = 0
    initial_cost = None
    rounds = max(0, int(options.outlier_rounds)) if options.outlier_sigma > 0 else 0
    for rnd in range(rounds + 1):
        v = _values(layout, cur, inlier)
        out, c_s, s_s = _run_compiled(st, layout.gauge_dof_removed, v)
        compile_s += c_s
        solve_s += s_s
        out = jax.tree_util.tree_map(np.asarray, out)
        steps += int(out["num_steps"]) - 1
        accepted += int(out["num_accepted"]) - 1
        if initial_cost is None:
            initial_cost = float(out["initial_cost"])
        cur = _apply(layout, cur, problem, out)
        if rnd == rounds:
            break
        sigma0 = float(out["sigma0"]) if "sigma0" in out else _sigma0_plain(layout, cur, inlier)
        nr = _normalized_residuals(cur, problem)
        new_inlier = inlier & (np.max(np.abs(nr), axis=1) <= options.outlier_sigma * sigma0)
        if np.array_equal(new_inlier, inlier):
            break
        inlier = new_inlier
    if layout.similarity_to_initial:
        cur = _similarity_to_initial(cur, problem, layout)
    termination, message = _termination(out, st)
    result = _build_result(layout, problem, cur, out, inlier, termination, message,
                           initial_cost, steps, accepted, compile_s, solve_s, options)
    if throw and not result.summary.success:
        raise SolveError(f"bundle adjustment did not converge: {result.summary.brief()}")
    return result


def _apply(layout: Layout, cur: BundleProblem, orig: BundleProblem, out) -> BundleProblem:
    """Write the free unknowns back; fixed entries are copied from `orig` bitwise."""
    st = layout.static
    intr = np.array(orig.intrinsics, dtype=np.float64, copy=True)
    cols = np.asarray(st.intr_cols, dtype=np.int64)
    fg, fi, fp = layout.free_groups, layout.free_images, layout.free_points
    if len(fg) and len(cols):
        intr[np.ix_(fg, cols)] = out["intrinsics"][np.ix_(fg, cols)]
    q = np.array(orig.quat_wxyz, dtype=np.float64, copy=True)
    t = np.array(orig.translation, dtype=np.float64, copy=True)
    if len(fi):
        # a rotation increment of exactly zero (gauge-held pose) keeps the input quaternion
        moved = fi[~np.all(np.asarray(out["y"]["rot"]) == 0, axis=1)]
        q[moved] = out["quat_wxyz"][moved]
        t[fi] = out["translation"][fi]
    X = np.array(orig.points, dtype=np.float64, copy=True)
    X[fp] = out["points"][fp]
    return cur.replace(intrinsics=intr, quat_wxyz=q, translation=t, points=X)


@partial(jax.jit, static_argnums=0)
def _project_jit(model_name, intr, quat, t, X, obs_cam, obs_img, obs_pt):
    model = get_model(model_name)
    R = so3.matrix_from_quat(quat / jnp.linalg.norm(quat, axis=1, keepdims=True))
    pc = jnp.einsum("nij,nj->ni", R[obs_img], X[obs_pt]) + t[obs_img]
    return jax.vmap(model.project)(intr[obs_cam], pc)


def _project_all(problem: BundleProblem):
    """Pixels (n_obs, 2) and valid flags of every observation at the problem's state."""
    uv, valid = _project_jit(problem.model, jnp.asarray(problem.intrinsics, jnp.float64),
                             jnp.asarray(problem.quat_wxyz, jnp.float64),
                             jnp.asarray(problem.translation, jnp.float64),
                             jnp.asarray(problem.points, jnp.float64),
                             jnp.asarray(np.asarray(problem.image_camera)[problem.obs_image]),
                             jnp.asarray(problem.obs_image), jnp.asarray(problem.obs_point))
    return np.asarray(uv), np.asarray(valid)


def _normalized_residuals(cur: BundleProblem, orig: BundleProblem):
    uv, _ = _project_all(cur)
    sigma = orig.obs_sigma_px if orig.obs_sigma_px is not None else np.ones(cur.num_observations)
    return (uv - np.asarray(cur.obs_pixels)) / np.asarray(sigma)[:, None]


def _sigma0_plain(layout, cur, inlier):
    nr = _normalized_residuals(cur, cur)[inlier]
    return float(np.sqrt(np.sum(nr * nr) / max(nr.size - 1, 1)))


def _similarity_to_initial(cur: BundleProblem, orig: BundleProblem, layout: Layout):
    """Inner constraints: the similarity X' = s Q X + T that maps the adjusted points and
    centres onto the initial ones in least squares (Umeyama), applied to points and poses."""
    from ._layout import _quat_to_matrix_np

    def centres(p):
        q = np.asarray(p.quat_wxyz, float)
        R = _quat_to_matrix_np(q / np.linalg.norm(q, axis=1, keepdims=True))
        return -np.einsum("nji,nj->ni", R, np.asarray(p.translation))
    A = np.concatenate([np.asarray(cur.points), centres(cur)])
    B = np.concatenate([np.asarray(orig.points), centres(orig)])
    ma, mb = A.mean(0), B.mean(0)
    A0, B0 = A - ma, B - mb
    U, S, Vt = np.linalg.svd(B0.T @ A0 / len(A))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    Q = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (np.sum(A0 * A0) / len(A))
    T = mb - s * Q @ ma
    X = s * np.asarray(cur.points) @ Q.T + T
    q = np.asarray(cur.quat_wxyz, float)
    R = _quat_to_matrix_np(q / np.linalg.norm(q, axis=1, keepdims=True))
    Rn = R @ Q.T
    tn = s * np.asarray(cur.translation) - np.einsum("nij,j->ni", Rn, T)
    qn = np.asarray(jax.jit(so3.quat_from_matrix)(jnp.asarray(Rn)))
    return cur.replace(points=X, quat_wxyz=qn, translation=tn)


def _build_result(layout, orig, cur, out, inlier, termination, message, initial_cost, steps,
                  accepted, compile_s, solve_s, options):
    st = layout.static
    model = get_model(orig.model)
    uv, valid = _project_all(cur)
    err = uv - np.asarray(cur.obs_pixels)
    e2 = np.sum(err * err, axis=1)
    rms = float(np.sqrt(np.mean(e2[inlier]))) if inlier.any() else float("nan")
    n_img = cur.num_images
    cnt = np.bincount(cur.obs_image[inlier], minlength=n_img)
    ssum = np.bincount(cur.obs_image[inlier], weights=e2[inlier], minlength=n_img)
    per_image = dict(rms_px=np.where(cnt > 0, np.sqrt(ssum / np.maximum(cnt, 1)), np.nan),
                     num_obs=cnt)
    sigma0 = float(out["sigma0"]) if "sigma0" in out else None
    cov = None
    intr_report = None
    if "intrinsics_cov" in out:
        cov = dict(camera_cov_unscaled=out["camera_cov_unscaled"], W=out["W"], Vinv=out["Vinv"],
                   sigma0_sq=sigma0 ** 2)
        intr_report = _intrinsics_report(layout, cur, out["intrinsics_cov"], bool(out["pd"]))
    summary = Summary(
        method=st.method, initial_cost=float(initial_cost), final_cost=float(out["final_cost"]),
        rms_px=rms, iterations=steps, accepted_steps=accepted, termination=termination,
        termination_message=message, compile_time_s=compile_s, solve_time_s=solve_s,
        sigma0=sigma0, num_outliers_rejected=int((~inlier).sum()),
        num_invalid=int((~valid).sum()), num_cameras=cur.num_cameras, num_images=n_img,
        num_points=cur.num_points, num_observations=cur.num_observations,
        linear_solver=st.linear_solver)
    check = _check_points(cur) if cur.check_xyz is not None and cur.check_obs_pixels is not None \
        and len(cur.check_obs_pixels) else None
    return BundleResult(problem=cur, summary=summary, intrinsics_report=intr_report,
                        per_image=per_image, check_points=check, _cov=cov, _layout=layout)


def _intrinsics_report(layout, cur, C, pd):
    st = layout.static
    model = get_model(cur.model)
    k = st.k
    groups = []
    for j, g in enumerate(layout.free_groups):
        names = [model.param_names[c] for c in st.intr_cols]
        vals = np.asarray(cur.intrinsics[g])[list(st.intr_cols)]
        Cg = C[j * k:(j + 1) * k, j * k:(j + 1) * k]
        sig = np.sqrt(np.maximum(np.diag(Cg), 0.0))
        corr = Cg / np.outer(np.where(sig > 0, sig, 1), np.where(sig > 0, sig, 1))
        t = vals / np.where(sig > 0, sig, np.inf)
        warn = []
        if not pd:
            warn.append("normal matrix not positive definite at the solution: covariance invalid")
        for a in range(k):
            for b in range(a + 1, k):
                if abs(corr[a, b]) > 0.9:
                    warn.append(f"|rho({names[a]}, {names[b]})| = {abs(corr[a, b]):.3f} > 0.9")
            if abs(t[a]) < 2.0:
                warn.append(f"{names[a]} insignificant: |t| = {abs(t[a]):.2f} < 2")
        groups.append(dict(camera=int(g), names=names, values=vals, sigma=sig, correlation=corr,
                           t_stat=t, warnings=warn))
    return groups


def _check_points(cur: BundleProblem):
    from ..geometry.triangulate import triangulate
    img = np.asarray(cur.check_obs_image)
    params = jnp.asarray(np.asarray(cur.intrinsics, float)[np.asarray(cur.image_camera)[img]])
    q = np.asarray(cur.quat_wxyz)[img]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    n_chk = len(cur.check_xyz)
    tri = triangulate(cur.model, params, jnp.asarray(q), jnp.asarray(np.asarray(cur.translation, float)[img]),
                      jnp.asarray(cur.check_obs_pixels, jnp.float64),
                      jnp.asarray(cur.check_obs_point), n_chk)
    X = np.asarray(tri["points"])
    ok = np.asarray(tri["valid"])
    resid = X - np.asarray(cur.check_xyz)
    r = resid[ok]
    rmse = np.sqrt(np.mean(r * r, axis=0)) if len(r) else np.full(3, np.nan)
    return dict(names=list(cur.check_names) if cur.check_names else None, xyz=X, residuals=resid,
                valid=ok, num_views=np.asarray(tri["num_views"]), rmse_x=float(rmse[0]),
                rmse_y=float(rmse[1]), rmse_z=float(rmse[2]),
                rmse_3d=float(np.sqrt(np.sum(rmse ** 2))))
