"""What a solve returns: `Summary` (Ceres-like), `BundleResult` (adjusted problem, per-image
and intrinsic reports, covariances, check points) and the host-side steps that build them."""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .._json import to_json
from ..camera import get_model
from ..geometry import so3
from .gauge import projection_centres
from .lm import Termination
from .execution import resolve as resolve_execution
from .plan import Plan
from ..model.problem import BundleProblem
from .records import CheckPointErrors, IntrinsicGroup, PerImage, PosteriorCovariance


class SolveError(RuntimeError):
    """Raised by solve(..., throw=True) when the solve did not converge."""


@dataclasses.dataclass
class Summary:
    """Outcome of a solve. Costs are 0.5 * sum of squared weighted (robustified) residuals.
    Times in s: compile_time_s (all compiles of this call), solve_time_s (the solve alone),
    covariance_time_s (the posterior covariance, 0 when off). execution: how the solve ran
    (SolveOptions.execution resolved)."""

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
    covariance_time_s: float = 0.0
    execution: str = "stepped"  # how the solve ran: "fused", "stepped" or "sharded"
    # why no covariance came with covariance=True (a singular system: what it leaves free)
    covariance_warning: str | None = None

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
    """Adjusted problem, summary and diagnostics."""

    problem: BundleProblem
    summary: Summary
    intrinsics_report: list[IntrinsicGroup] | None
    per_image: PerImage
    check_points: CheckPointErrors | None
    covariance: PosteriorCovariance | None = dataclasses.field(default=None, repr=False)
    plan: Plan | None = dataclasses.field(default=None, repr=False)

    @property
    def state(self) -> BundleProblem:
        return self.problem

    @property
    def _cov(self) -> PosteriorCovariance | None:  # the name earlier versions used
        return self.covariance

    @property
    def _plan(self) -> Plan | None:  # the name earlier versions used
        return self.plan

    def _free_camera_columns(self):
        """(flat columns, labels) of the free camera-side unknowns, named by the plan's
        parameter blocks (`Plan.layout`: "image3.wx", "frame0.tz", "X.wy", "camera0.f")."""
        plan = self.plan
        st = plan.structure
        cols = [c for i in np.flatnonzero(plan.image_free) for c in range(6 * i, 6 * i + 6)]
        cols += [6 * st.n_img + st.k * g + j for g in range(st.n_cam) for j in range(st.k)
                 if plan.intr_mask[g, j] > 0]
        cols += [st.kept_col0 + 3 * j + c for j, p in enumerate(st.kept_points)
                 if plan.point_mask[p] > 0 for c in range(3)]
        cols = np.asarray(cols, np.int64)
        return cols, plan.layout.labels(cols)

    def camera_covariance(self) -> dict:
        """Posterior covariance of the free camera-side unknowns: dict(cov (n, n), labels).
        Order: per free image (omega_x, omega_y, omega_z, t_x, t_y, t_z) -- omega is a left
        rotation increment in rad -- then per intrinsic group its free intrinsics, then the
        free kept points (X, Y, Z in m; points a scale bar or similar term couples). A rig
        problem's pose blocks are its free sensors (sensor_from_rig), then its frames."""
        if self.covariance is None:
            raise ValueError(self.summary.covariance_warning
                             or "No covariance: solve with SolveOptions(covariance=True).")
        cols, labels = self._free_camera_columns()
        c = self.covariance
        from .covariance import COV_DENSE_MAX

        if not isinstance(c.camera_cov_unscaled, np.ndarray) and len(cols) > COV_DENSE_MAX:
            raise ValueError(f"camera_covariance() is the dense {len(cols)} x {len(cols)} "
                             "matrix, which this block's selected inverse does not hold; read "
                             "pose_sigmas(), point_sigmas() or covariance.camera(rows, cols).")
        return dict(cov=c.sigma0_sq * c.camera(*np.ix_(cols, cols)), labels=labels)

    def pose_sigmas(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Per image, from the posterior covariance: the sigma of its projection centre
        C = -R^T t along the world axes (n_img, 3) in m, and of its rotation (n_img, 3) in
        degrees about the camera's own axes (the left perturbation R = exp(omega) R_hat);
        NaN for an image whose pose is held. None without a covariance, or for a rig problem
        (its pose blocks are sensors and frames, `camera_covariance` labels them)."""
        if self.covariance is None or self.problem.rig is not None:
            return None
        n = self.problem.num_images
        c = self.covariance
        idx = 6 * np.arange(n)[:, None] + np.arange(6)
        C6 = c.sigma0_sq * c.camera(idx[:, :, None], idx[:, None, :])
        q = np.asarray(self.problem.quat_wxyz, np.float64)
        from ..geometry.so3_np import matrix_from_quat

        Rt = np.swapaxes(matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True)), 1, 2)
        t = np.asarray(self.problem.translation, np.float64)
        tx = np.zeros((n, 3, 3))
        tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
        tx -= np.swapaxes(tx, 1, 2)
        # C = -R^T t with R = exp(omega) R_hat: dC/domega = -R_hat^T [t]x, dC/dt = -R_hat^T
        J = np.concatenate([-Rt @ tx, -Rt], axis=2)
        cov_c = J @ C6 @ np.swapaxes(J, 1, 2)
        pos = np.sqrt(np.maximum(np.einsum("nii->ni", cov_c), 0.0))
        rot = np.degrees(np.sqrt(np.maximum(np.einsum("nii->ni", C6[:, :3, :3]), 0.0)))
        held = ~np.any(np.asarray(c.cmask)[idx] > 0, axis=1)
        pos[held] = rot[held] = np.nan
        return pos, rot

    def point_sigmas(self, chunk_pairs: int = 1 << 18) -> np.ndarray | None:
        """(n_pt, 3) posterior sigma of every point along the world axes (m): the square roots
        of the diagonal of `point_covariance` for all points at once, NaN for held or
        inestimable points; None without a covariance. Summed over each point's observation
        pairs in chunks of `chunk_pairs`, so memory stays bounded on large blocks."""
        if self.covariance is None:
            return None
        c = self.covariance
        index = self.plan.index
        obs_pt, obs_img = np.asarray(index["obs_pt"]), np.asarray(index["obs_img"])
        img_cols = np.asarray(index["img_cols"])  # an observation's columns are its image's
        n_pt, n_img = self.problem.num_points, img_cols.shape[0]
        W = np.asarray(c.W)
        a, b = _point_pairs(obs_pt, n_pt)
        # S^-1 is read once per image pair that shares a point, not once per observation pair
        pair, pair_of = np.unique(obs_img[a] * n_img + obs_img[b], return_inverse=True)
        ca, cb = img_cols[pair // n_img], img_cols[pair % n_img]
        G = np.concatenate([c.camera(ca[k:k + chunk_pairs, :, None], cb[k:k + chunk_pairs, None, :])
                            for k in range(0, len(pair), chunk_pairs)]) if len(pair) else \
            np.zeros((0, img_cols.shape[1], img_cols.shape[1]))
        M = np.zeros((n_pt, 9))
        for k in range(0, len(a), chunk_pairs):
            ia, ib = a[k:k + chunk_pairs], b[k:k + chunk_pairs]
            m = np.matmul(W[ia].transpose(0, 2, 1),  # (batched matmul: far faster than einsum)
                          np.matmul(G[pair_of[k:k + chunk_pairs]], W[ib]))
            for e in range(9):
                M[:, e] += np.bincount(obs_pt[ia], weights=m[:, e // 3, e % 3], minlength=n_pt)
        Vi = np.asarray(c.Vinv)
        cov = c.sigma0_sq * (Vi + Vi @ M.reshape(n_pt, 3, 3) @ Vi)
        out = np.sqrt(np.maximum(np.einsum("pii->pi", cov), 0.0))
        out[~(np.asarray(c.active) > 0)] = np.nan
        st = self.plan.structure
        for j, p in enumerate(st.kept_points):  # camera-side unknowns: their own diagonal
            d = c.camera_diagonal()[st.kept_col0 + 3 * j:][:3]
            out[p] = np.sqrt(np.maximum(c.sigma0_sq * d, 0.0)) if np.all(d > 0) else np.nan
        return out

    def point_covariance(self, idx) -> np.ndarray:
        """(len(idx), 3, 3) posterior covariance of points idx (held points: zeros):
        V^-1 + V^-1 W^T Sigma_c W V^-1, times sigma0^2."""
        if self.covariance is None:
            raise ValueError(self.summary.covariance_warning
                             or "No covariance: solve with SolveOptions(covariance=True).")
        c = self.covariance
        index = self.plan.index
        cols, obs_pt = index["obs_cols"], index["obs_pt"]
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        out = np.zeros((len(idx), 3, 3))
        for j, p in enumerate(idx):
            if not c.active[p]:
                continue
            Vi = c.Vinv[p]
            obs = np.flatnonzero(obs_pt == p)
            Wp = c.W[obs]  # (n, m, 3)
            cc = cols[obs]
            M = np.zeros((3, 3))
            for a in range(len(obs)):
                for b in range(len(obs)):
                    M += Wp[a].T @ c.camera(*np.ix_(cc[a], cc[b])) @ Wp[b]
            out[j] = c.sigma0_sq * (Vi + Vi @ M @ Vi)
        return out

    def report(self) -> dict:
        """JSON-able dict (what report.json holds)."""
        s = self.summary
        d = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)}
        d["per_image"] = {k: np.asarray(v).tolist() for k, v in self.per_image.items()}
        sig = self.pose_sigmas()
        if sig is not None:  # per image, null where the pose is held
            d["per_image"]["sigma_position_m"], d["per_image"]["sigma_rotation_deg"] = sig
        d["intrinsics"] = self.intrinsics_report
        d["check_points"] = None if self.check_points is None else {
            k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
            for k, v in self.check_points.items()}
        return to_json(d)


def _point_pairs(obs_pt, n_pt) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair (a, b) of observations of one point, a == b included: (P,) int64
    each, P = sum over points of (observations)^2."""
    order = np.argsort(obs_pt, kind="stable")
    cnt = np.bincount(obs_pt, minlength=n_pt)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    per_obs = cnt[obs_pt[order]]  # for each (sorted) observation a: its point's track length
    a = np.repeat(order, per_obs)
    first = np.repeat(start[obs_pt[order]], per_obs)
    offset = np.arange(len(a)) - np.repeat(np.cumsum(per_obs) - per_obs, per_obs)
    return a, order[first + offset]


def termination_of(plan: Plan, out) -> tuple[str, str]:
    """(termination name, message) of a core output."""
    code = Termination(int(out["termination"]))
    if bool(out["max_steps_reached"]):
        return "max_steps", Termination.RUNNING.message
    if bool(out["nonfinite"]) or code == Termination.NONFINITE or not np.isfinite(
            float(out["final_cost"])):
        return "nonfinite", Termination.NONFINITE.message
    if not bool(out["successful"]):
        return "failed", "the optimistix solve did not succeed"
    if plan.options.method == "gn" and float(out["final_cost"]) > float(out["initial_cost"]) * (
            1 + 1e-9):
        return "diverged", "Gauss-Newton increased the cost"
    if code == Termination.RUNNING:
        return "max_steps", code.message
    return "converged", code.message


def apply_solution(plan: Plan, cur: BundleProblem, orig: BundleProblem, out) -> BundleProblem:
    """Write the free unknowns back; held entries are copied from `orig` bitwise."""
    st = plan.structure
    intr = np.array(orig.intrinsics, dtype=np.float64, copy=True)
    cols = np.asarray(st.intr_cols, dtype=np.int64)
    if len(cols):
        sub = intr[:, cols]
        intr[:, cols] = np.where(plan.intr_mask > 0, out["intrinsics"][:, cols], sub)
    if orig.rig is not None:
        qb, tb = orig.rig.block_poses()
        q, t = qb.copy(), tb.copy()
    else:
        q = np.array(orig.quat_wxyz, dtype=np.float64, copy=True)
        t = np.array(orig.translation, dtype=np.float64, copy=True)
    # a rotation increment of exactly zero (a held pose) keeps the input quaternion
    moved = ~np.all(np.asarray(out["y"].rot) == 0, axis=1)
    q[moved] = out["quat_wxyz"][moved]
    tmask = plan.image_free
    t[tmask] = out["translation"][tmask]
    X = np.array(orig.points, dtype=np.float64, copy=True)
    pf = plan.point_mask > 0
    X[pf] = out["points"][pf]
    if orig.rig is not None:  # blocks -> the rig, and each image's composed pose
        rig = orig.rig.with_blocks(q, t)
        q, t = rig.compose()
        return cur.replace(intrinsics=intr, quat_wxyz=q, translation=t, points=X, rig=rig)
    return cur.replace(intrinsics=intr, quat_wxyz=q, translation=t, points=X)


@partial(jax.jit, static_argnums=0)
def _project_jit(model_name, intr, quat, t, X, obs_cam, obs_img, obs_pt):
    model = get_model(model_name)
    R = so3.matrix_from_quat(quat / jnp.linalg.norm(quat, axis=1, keepdims=True))
    pc = jnp.einsum("nij,nj->ni", R[obs_img], X[obs_pt]) + t[obs_img]
    return jax.vmap(model.project)(intr[obs_cam], pc)


def project_all(problem: BundleProblem):
    """Pixels (n_obs, 2) and valid flags of every observation at the problem's state."""
    uv, valid = _project_jit(problem.model, jnp.asarray(problem.intrinsics, jnp.float64),
                             jnp.asarray(problem.quat_wxyz, jnp.float64),
                             jnp.asarray(problem.translation, jnp.float64),
                             jnp.asarray(problem.points, jnp.float64),
                             jnp.asarray(np.asarray(problem.image_camera)[problem.obs_image]),
                             jnp.asarray(problem.obs_image), jnp.asarray(problem.obs_point))
    return np.asarray(uv), np.asarray(valid)


def normalized_residuals(cur: BundleProblem, orig: BundleProblem):
    uv, _ = project_all(cur)
    sigma = orig.obs_sigma_px if orig.obs_sigma_px is not None else np.ones(cur.num_observations)
    return (uv - np.asarray(cur.obs_pixels)) / np.asarray(sigma)[:, None]


def sigma0_plain(cur, inlier):
    nr = normalized_residuals(cur, cur)[inlier]
    return float(np.sqrt(np.sum(nr * nr) / max(nr.size - 1, 1)))


def similarity_to_initial(cur: BundleProblem, orig: BundleProblem):
    """Inner constraints: the similarity X' = s Q X + T that maps the adjusted points and
    centres onto the initial ones in least squares (Umeyama), applied to points and poses."""
    from ..geometry.similarity import umeyama
    from ..geometry.so3_np import matrix_from_quat

    A = np.concatenate([np.asarray(cur.points), projection_centres(cur.quat_wxyz, cur.translation)])
    B = np.concatenate([np.asarray(orig.points),
                        projection_centres(orig.quat_wxyz, orig.translation)])
    s, Q, T = umeyama(A, B)
    X = s * np.asarray(cur.points) @ Q.T + T
    q = np.asarray(cur.quat_wxyz, float)
    Rn = matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True)) @ Q.T
    tn = s * np.asarray(cur.translation) - np.einsum("nij,j->ni", Rn, T)
    qn = np.asarray(jax.jit(so3.quat_from_matrix)(jnp.asarray(Rn)))
    return cur.replace(points=X, quat_wxyz=qn, translation=tn)


def build_result(plan: Plan, orig, cur, out, inlier, initial_cost, steps, accepted, compile_s,
                 solve_s, covariance_s=0.0, null=None) -> BundleResult:
    """The BundleResult of a finished solve; null: `covariance.null_direction` where the
    covariance's factorisation failed (then no covariance, and a warning naming the
    unknowns it leaves undetermined, rather than NaN sigmas)."""
    st = plan.structure
    termination, message = termination_of(plan, out)
    uv, valid = project_all(cur)
    err = uv - np.asarray(cur.obs_pixels)
    e2 = np.sum(err * err, axis=1)
    used = inlier.copy()  # observations in the adjustment: not rejected, finite sigma
    if cur.obs_sigma_px is not None:
        used &= np.isfinite(np.asarray(cur.obs_sigma_px, np.float64))
    rms = float(np.sqrt(np.mean(e2[used]))) if used.any() else float("nan")
    n_img = cur.num_images
    cnt = np.bincount(cur.obs_image[used], minlength=n_img)
    ssum = np.bincount(cur.obs_image[used], weights=e2[used], minlength=n_img)
    per_image = PerImage(rms_px=np.where(cnt > 0, np.sqrt(ssum / np.maximum(cnt, 1)), np.nan),
                         num_obs=cnt)
    sigma0 = float(out["sigma0"]) if "sigma0" in out else None
    cov = intr_report = cov_warning = None
    if "intrinsics_cov" in out and not bool(out["pd"]):
        from .covariance import describe_null

        where = "" if null is None else f"; it leaves undetermined {describe_null(plan.layout, null)}"
        cov_warning = ("posterior covariance not computed: the normal matrix is singular at the "
                       f"solution{where}. Hold those unknowns (Refine), add observations or "
                       "control that fix them, or choose a gauge that does.")
    elif "intrinsics_cov" in out:
        cov = PosteriorCovariance(camera_cov_unscaled=out["camera_cov_unscaled"], W=out["W"],
                                  Vinv=out["Vinv"], active=out["active"], sigma0_sq=sigma0 ** 2,
                                  cmask=out["cmask"], redundancy=float(out["redundancy"]))
        ni = 6 * plan.structure.n_img  # the intrinsic columns follow the pose blocks'
        intr_report = intrinsics_report(
            plan, cur, lambda sl: cov.sigma0_sq * cov.camera(*np.ix_(ni + sl, ni + sl)))
    summary = Summary(
        method=plan.options.method, initial_cost=float(initial_cost),
        final_cost=float(out["final_cost"]), rms_px=rms, iterations=steps,
        accepted_steps=accepted, termination=termination, termination_message=message,
        compile_time_s=compile_s, solve_time_s=solve_s, sigma0=sigma0,
        num_outliers_rejected=int((~inlier).sum()), num_invalid=int((~valid).sum()),
        num_cameras=cur.num_cameras, num_images=n_img, num_points=cur.num_points,
        num_observations=cur.num_observations, linear_solver=st.linear_solver,
        covariance_time_s=covariance_s, execution=resolve_execution(plan.options),
        covariance_warning=cov_warning)
    check = (check_points(cur) if cur.check_xyz is not None and cur.check_obs_pixels is not None
             and len(cur.check_obs_pixels) else None)
    return BundleResult(problem=cur, summary=summary, intrinsics_report=intr_report,
                        per_image=per_image, check_points=check, covariance=cov, plan=plan)


def intrinsics_report(plan: Plan, cur, block):
    """Per intrinsic group with free parameters: values, sigma, correlation, t-statistics and
    warnings (|rho| > 0.9, |t| < 2). block(sl): the posterior covariance (sigma0^2 included)
    of the intrinsic columns sl (group g's parameter j is column g k + j) from a valid
    (positive definite) covariance; a singular one gets no report
    (`Summary.covariance_warning`)."""
    st = plan.structure
    model = get_model(cur.model)
    k = st.k
    groups = []
    for g in range(st.n_cam):
        free = np.flatnonzero(plan.intr_mask[g] > 0)
        if not free.size:
            continue
        cols = [st.intr_cols[j] for j in free]
        names = [model.param_names[c] for c in cols]
        vals = np.asarray(cur.intrinsics[g])[cols]
        sl = g * k + free
        Cg = block(sl)
        sig = np.sqrt(np.maximum(np.diag(Cg), 0.0))
        corr = Cg / np.outer(np.where(sig > 0, sig, 1), np.where(sig > 0, sig, 1))
        t = vals / np.where(sig > 0, sig, np.inf)
        warn = []
        for a in range(len(free)):
            for b in range(a + 1, len(free)):
                if abs(corr[a, b]) > 0.9:
                    warn.append(f"|rho({names[a]}, {names[b]})| = {abs(corr[a, b]):.3f} > 0.9")
            if abs(t[a]) < 2.0:
                warn.append(f"{names[a]} insignificant: |t| = {abs(t[a]):.2f} < 2")
        groups.append(IntrinsicGroup(camera=int(g), names=names, values=vals, sigma=sig,
                                     correlation=corr, t_stat=t, warnings=warn))
    return groups


def check_points(cur: BundleProblem):
    """Check points triangulated from the adjusted cameras and compared with their surveyed
    coordinates (evaluation only: they never enter the adjustment)."""
    from ..geometry.triangulate import triangulate
    img = np.asarray(cur.check_obs_image)
    params = jnp.asarray(np.asarray(cur.intrinsics, float)[np.asarray(cur.image_camera)[img]])
    q = np.asarray(cur.quat_wxyz)[img]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    n_chk = len(cur.check_xyz)
    tri = triangulate(cur.model, params, jnp.asarray(q),
                      jnp.asarray(np.asarray(cur.translation, float)[img]),
                      jnp.asarray(cur.check_obs_pixels, jnp.float64),
                      jnp.asarray(cur.check_obs_point), n_chk)
    X = np.asarray(tri["points"])
    ok = np.asarray(tri["valid"])
    resid = X - np.asarray(cur.check_xyz)
    r = resid[ok]
    rmse = np.sqrt(np.mean(r * r, axis=0)) if len(r) else np.full(3, np.nan)
    return CheckPointErrors(names=list(cur.check_names) if cur.check_names else None, xyz=X,
                            residuals=resid, valid=ok, num_views=np.asarray(tri["num_views"]),
                            rmse_x=float(rmse[0]), rmse_y=float(rmse[1]), rmse_z=float(rmse[2]),
                            rmse_3d=float(np.sqrt(np.sum(rmse ** 2))))
