"""Redundancy numbers, variance components and Baarda's data snooping of an adjusted block.

Every observation row of the adjustment is whitened, e = v / sigma (v: residual, sigma: its
current standard deviation). Its redundancy number r = 1 - a^T N^-1 a (a: the whitened row of
the Jacobian, N: the normal matrix) is the share of a blunder in it that shows in its own
residual; var(e) = r under the model, so w = e / sqrt(r) is Baarda's normalised residual. The
rows come in groups (tie image observations, control-point marker observations, GCP
coordinates in XY and in Z, camera positions in XY and in Z, intrinsic priors); a group's
redundancy is the sum of its rows' r and its variance component the ratio Omega / r of its
weighted square sum to its redundancy (Foerstner's estimator).

N^-1 is never formed: with the points eliminated (N = [[U, W], [W^T, V]], S = U - W V^-1 W^T
the reduced camera system), a row a = [u; q] over camera columns u and one point's columns q
has a^T N^-1 a = g^T S^-1 g + q^T V_p^-1 q with g = u - W_p V_p^-1 q (W_p the point's column of
W), and a point-prior row has a^T N^-1 a = w^2 (V_p^-1 + V_p^-1 W_p^T S^-1 W_p V_p^-1)_dd.
Only the few rows of the control groups are evaluated (their points' W_p and S^-1 from the
solve's posterior covariance); the tie group's redundancy is what is left of the total, so the
cost does not grow with the tie observations.

The tie group carries the robust loss: its square sum is the robust cost, divided by the
loss's consistency factor (its mean over Gaussian residuals, `loss_consistency`), so a block
without outliers gets the same estimate as with the plain loss.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache, partial

import numpy as np

GROUPS = ("tie", "marker", "gcp_xy", "gcp_z", "position_xy", "position_z", "intrinsic_prior")
GROUP_TEXT = {"tie": "tie-point image observations (px)",
              "marker": "control-point marker observations (px)",
              "gcp_xy": "GCP coordinates X, Y (m)", "gcp_z": "GCP coordinates Z (m)",
              "position_xy": "camera positions X, Y (m)", "position_z": "camera positions Z (m)",
              "intrinsic_prior": "intrinsic priors (prior sigma units)"}
MIN_REDUNDANCY = 3.0  # a group below this keeps its a-priori sigma (its estimate is too noisy)
MIN_ROW_REDUNDANCY = 1e-3  # rows below this are uncontrolled: a blunder there cannot be seen


@dataclasses.dataclass
class RowGroup:
    """The rows of one control group. e (n, c): whitened residuals; r (n, c): redundancy
    numbers (NaN where a row does not exist, e.g. an inactive axis); owner (n,): the marker
    observation index into the problem, the control point index, the image or the group."""

    e: np.ndarray
    r: np.ndarray
    owner: np.ndarray
    qvv: np.ndarray | None = None  # (n, 2, 2) whitened Q_vv blocks of 2-D observations


@dataclasses.dataclass
class BlockStatistics:
    """Row statistics of one adjusted block at its current weights.

    groups: name -> RowGroup for marker, gcp (c = 3: x, y, z), position (c = 3) and
    intrinsic_prior (c = k); total_redundancy: rows minus unknowns; tie_redundancy: what the
    other groups leave of it; tie_omega: the tie rows' robust square sum over the loss's
    consistency factor; tie_rows: their number."""

    groups: dict
    total_redundancy: float
    tie_redundancy: float
    tie_omega: float
    tie_rows: int

    def components(self) -> dict:
        """{group: (omega, redundancy, rows)} of the variance-component groups."""
        out = {"tie": (self.tie_omega, self.tie_redundancy, self.tie_rows)}
        for name, cols in (("marker", None), ("gcp_xy", [0, 1]), ("gcp_z", [2]),
                           ("position_xy", [0, 1]), ("position_z", [2]),
                           ("intrinsic_prior", None)):
            key = name.split("_")[0] if name.startswith(("gcp", "position")) else name
            g = self.groups.get(key)
            if g is None:
                continue
            e = g.e if cols is None else g.e[:, cols]
            r = g.r if cols is None else g.r[:, cols]
            ok = np.isfinite(r)
            out[name] = (float(np.sum(e[ok] ** 2)), float(np.sum(r[ok])), int(ok.sum()))
        return out


@lru_cache(maxsize=None)
def loss_consistency(loss: str, scale: float) -> float:
    """E[rho(s)] / E[s] for a 2-D Gaussian residual (s ~ chi^2 with 2 degrees of freedom): the
    factor by which the robust cost under-counts a block without outliers (1 for trivial)."""
    if loss == "trivial":
        return 1.0
    from ..ba.residuals import rho

    s = np.linspace(0.0, 80.0, 160001)
    dens = 0.5 * np.exp(-0.5 * s)
    val = np.asarray(rho(loss, s, float(scale)), np.float64)
    return float(np.trapezoid(val * dens, s) / 2.0)


def _jit_marker_jacobians(model_name, intr_cols):
    import jax

    from ..ba import residuals as res
    from ..camera import get_model

    kern = partial(res.reprojection_jacobian, get_model(model_name), "trivial", 1.0, intr_cols)
    return jax.jit(jax.vmap(kern))


_MARKER_JAC = {}


def _marker_rows(problem, plan, obs_idx, weight):
    """Whitened residual e (n, 2), camera Jacobian (n, 2, m) and point Jacobian (n, 2, 3) of
    observations obs_idx at the adjusted state (rotation increments about the adjusted
    rotations: the covariance's tangent)."""
    import jax.numpy as jnp

    from ..geometry import so3_np

    st = plan.structure
    key = (problem.model, tuple(st.intr_cols))
    if key not in _MARKER_JAC:
        _MARKER_JAC[key] = _jit_marker_jacobians(*key)
    img = np.asarray(problem.obs_image)[obs_idx]
    pt = np.asarray(problem.obs_point)[obs_idx]
    q = np.asarray(problem.quat_wxyz, np.float64)[img]
    R = so3_np.matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))
    theta = np.asarray(problem.intrinsics, np.float64)[np.asarray(problem.image_camera)[img]]
    eye = np.broadcast_to(np.eye(3), (len(obs_idx), 3, 3))
    e, Jc, Jp = _MARKER_JAC[key](jnp.asarray(theta), jnp.asarray(R), jnp.asarray(eye),
                                 jnp.asarray(np.asarray(problem.translation, np.float64)[img]),
                                 jnp.asarray(np.asarray(problem.points, np.float64)[pt]),
                                 jnp.asarray(np.asarray(problem.obs_pixels, np.float64)[obs_idx]),
                                 jnp.asarray(weight, jnp.float64))
    return np.asarray(e), np.asarray(Jc), np.asarray(Jp)


class _Inverse:
    """The pieces of N^-1 that the control rows need (module docstring)."""

    def __init__(self, result):
        c = result.covariance
        self.plan = result.plan
        self.n_c = self.plan.structure.n_c
        self.cov = c
        self.W = np.asarray(c.W)
        self.Vinv = np.asarray(c.Vinv)
        self.active = np.asarray(c.active) > 0
        self.cols = np.asarray(self.plan.index["obs_cols"])
        self.obs_pt = np.asarray(self.plan.index["obs_pt"])
        self._Wp = {}

    def Wp(self, p):
        """(n_c + 1, 3) column of W of point p (the last row: the dump column)."""
        if p not in self._Wp:
            out = np.zeros((self.n_c + 1, 3))
            obs = np.flatnonzero(self.obs_pt == p)
            for o in obs:
                np.add.at(out, self.cols[o], self.W[o])
            self._Wp[p] = out
        return self._Wp[p]

    def quad(self, g):
        """g^T S^-1 g for g (n_c + 1, c), over its non-zero rows only."""
        nz = np.flatnonzero(np.any(g != 0, axis=1))
        G = g[nz]
        return G.T @ self.cov.camera(*np.ix_(nz, nz)) @ G

    def point_cov(self, p):
        """Unscaled 3 x 3 covariance of point p."""
        Vi = self.Vinv[p]
        Wp = self.Wp(p)
        return Vi + Vi @ self.quad(Wp) @ Vi


def block_statistics(result, prep, marker_obs, loss: str, loss_scale: float) -> BlockStatistics:
    """Row statistics (module docstring) of a block run. result: its BundleResult (solved
    with covariance); prep: the PreparedBlock; marker_obs: the active marker observation
    indices (finite sigma); loss, loss_scale: the tie observations' robust loss."""
    from ..ba.residuals import rho

    if result.covariance is None:
        raise ValueError("block statistics need the posterior covariance (SolveOptions("
                         "covariance=True) at a non-singular solution): "
                         f"{result.summary.covariance_warning or 'it was not computed'}")
    inv = _Inverse(result)
    p = result.problem
    plan = inv.plan
    sig = np.asarray(p.obs_sigma_px, np.float64)
    groups = {}
    red_other = 0.0

    marker_obs = np.asarray(marker_obs, np.int64)
    marker_obs = marker_obs[np.isfinite(sig[marker_obs])]  # left-out rows are no rows
    if marker_obs.size:
        e, Jc, Jp = _marker_rows(p, plan, marker_obs, 1.0 / sig[marker_obs])
        r = np.full((len(marker_obs), 2), np.nan)
        qvv = np.zeros((len(marker_obs), 2, 2))
        for i, o in enumerate(marker_obs):
            pt = int(p.obs_point[o])
            u = np.zeros((inv.n_c + 1, 2))
            np.add.at(u, inv.cols[o], Jc[i].T)
            if inv.active[pt]:
                Vi = inv.Vinv[pt]
                g = u - inv.Wp(pt) @ (Vi @ Jp[i].T)
                h = inv.quad(g) + Jp[i] @ Vi @ Jp[i].T
            else:
                h = inv.quad(u)
            r[i] = 1.0 - np.diag(h)
            qvv[i] = np.eye(2) - h
        groups["marker"] = RowGroup(e=e, r=np.clip(r, 0.0, 1.0), owner=marker_obs, qvv=qvv)
        red_other += float(np.nansum(groups["marker"].r))

    if p.gcp_point is not None and len(p.gcp_point):
        gs = np.asarray(p.gcp_sigma, np.float64)
        w = np.where(np.isfinite(gs) & (gs > 0), 1.0 / np.where(gs > 0, gs, 1.0), 0.0)
        X = np.asarray(p.points, np.float64)[np.asarray(p.gcp_point)]
        e = np.where(w > 0, (X - np.asarray(p.gcp_xyz)) * w, np.nan)
        r = np.full(e.shape, np.nan)
        for j, pt in enumerate(np.asarray(p.gcp_point)):
            if not np.any(w[j] > 0):
                continue
            Q = inv.point_cov(int(pt)) if inv.active[pt] else np.zeros((3, 3))
            r[j] = np.where(w[j] > 0, 1.0 - w[j] ** 2 * np.diag(Q), np.nan)
        groups["gcp"] = RowGroup(e=e, r=np.clip(r, 0.0, 1.0), owner=np.arange(len(e)))
        red_other += float(np.nansum(groups["gcp"].r))

    if p.position_prior_xyz is not None:
        groups["position"] = _position_rows(p, inv)
        red_other += float(np.nansum(groups["position"].r))

    if p.intrinsic_prior_mean is not None:
        g = _intrinsic_rows(p, plan, inv)
        if g is not None:
            groups["intrinsic_prior"] = g
            red_other += float(np.nansum(g.r))

    total = float(result.covariance.redundancy)
    n_tie = prep.num_tie_obs
    tie_sig = sig[:n_tie]
    act = np.isfinite(tie_sig)
    from ..ba.result import project_all

    uv, valid = project_all(p)
    d = (uv[:n_tie] - np.asarray(p.obs_pixels)[:n_tie]) / np.where(act, tie_sig, 1.0)[:, None]
    s = np.sum(d * d, axis=1)[act & valid[:n_tie]]
    omega = float(np.sum(np.asarray(rho(loss, s, float(loss_scale))))) if loss != "trivial" \
        else float(np.sum(s))
    omega /= loss_consistency(loss, float(loss_scale))
    return BlockStatistics(groups=groups, total_redundancy=total,
                           tie_redundancy=max(total - red_other, 0.0), tie_omega=omega,
                           tie_rows=int(2 * np.sum(act & valid[:n_tie])))


def _position_rows(p, inv) -> RowGroup:
    import jax
    import jax.numpy as jnp

    from ..ba.residuals import camera_center_residual
    from ..geometry import so3, so3_np

    ps = np.asarray(p.position_prior_sigma, np.float64)
    ok = np.all(np.isfinite(ps) & (ps > 0), axis=1)
    w = np.where(ok[:, None], 1.0 / np.where(ok[:, None], ps, 1.0), 0.0)
    q = np.asarray(p.quat_wxyz, np.float64)
    R0 = so3_np.matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))
    t = np.asarray(p.translation, np.float64)
    xyz = np.nan_to_num(np.asarray(p.position_prior_xyz, np.float64))

    def row(z, r0, xyz, wt):
        return camera_center_residual(so3.exp(z[:3]) @ r0, z[3:], xyz, wt)

    z = np.concatenate([np.zeros_like(t), t], axis=1)
    e = np.asarray(jax.vmap(row)(jnp.asarray(z), jnp.asarray(R0), jnp.asarray(xyz), jnp.asarray(w)))
    J = np.asarray(jax.vmap(jax.jacfwd(row))(jnp.asarray(z), jnp.asarray(R0), jnp.asarray(xyz),
                                            jnp.asarray(w)))
    r = np.full(e.shape, np.nan)
    for i in np.flatnonzero(ok):
        cols = np.arange(6 * i, 6 * i + 6)
        h = J[i] @ inv.cov.camera(*np.ix_(cols, cols)) @ J[i].T
        r[i] = 1.0 - np.diag(h)
    e = np.where(ok[:, None], e, np.nan)
    return RowGroup(e=e, r=np.clip(r, 0.0, 1.0), owner=np.arange(len(e)))


def _intrinsic_rows(p, plan, inv):
    from ..ba.adjustment import _intrinsic_prior

    st = plan.structure
    prior = _intrinsic_prior(plan, p)
    L = np.asarray(prior.sqrt_info)
    if not np.any(L != 0):
        return None
    cols = np.asarray(st.intr_cols)
    d = np.asarray(p.intrinsics, np.float64)[:, cols] - np.asarray(prior.mean)
    e = np.einsum("gij,gj->gi", L, d)
    r = np.full(e.shape, np.nan)
    for g in range(st.n_cam):
        rows = np.flatnonzero(np.any(L[g] != 0, axis=1))
        if not rows.size:
            continue
        c = 6 * st.n_img + st.k * g + np.arange(st.k)
        h = L[g] @ inv.cov.camera(*np.ix_(c, c)) @ L[g].T
        r[g, rows] = 1.0 - np.diag(h)[rows]
    e = np.where(np.isfinite(r), e, np.nan)
    return RowGroup(e=e, r=np.clip(r, 0.0, 1.0), owner=np.arange(st.n_cam))


def normalised_residuals(e, r, omega, redundancy, estimated: bool):
    """Baarda's w = e / sqrt(r) of rows (e, r: same shape) and their group's (omega,
    redundancy). estimated: the group's sigma was estimated from these same residuals, so each
    row is tested against the variance factor of the others (the externally studentised
    residual: a blunder does not inflate the sigma it is judged by). NaN where r is below
    MIN_ROW_REDUNDANCY (the row is uncontrolled). Returns (w, degrees of freedom or inf)."""
    e = np.asarray(e, np.float64)
    r = np.asarray(r, np.float64)
    ok = np.isfinite(r) & (r >= MIN_ROW_REDUNDANCY)
    w = np.full(e.shape, np.nan)
    if not estimated:
        w[ok] = e[ok] / np.sqrt(r[ok])
        return w, np.inf
    # leave the whole owner (the last axis: its rows) out of the variance factor
    own_omega = np.nansum(np.where(ok, e * e / np.where(ok, r, 1.0), 0.0), axis=-1, keepdims=True)
    own_r = np.nansum(np.where(ok, r, 0.0), axis=-1, keepdims=True)
    dof = redundancy - own_r
    # the others' variance factor where they are enough to estimate one (else the group's
    # current sigma, which includes the row: conservative); never below a tenth of it, so a
    # group of few, very consistent rows does not turn an ordinary residual into a blunder
    f = np.where(dof >= MIN_REDUNDANCY, (omega - own_omega) / np.maximum(dof, 1.0), 1.0)
    f = np.broadcast_to(np.maximum(f, 0.1), e.shape)
    w[ok] = e[ok] / np.sqrt(r[ok] * f[ok])
    return w, float(max(redundancy - 1.0, 1.0))


def normalised_markers(g: RowGroup, omega, redundancy, estimated: bool):
    """One test per 2-D marker observation: w = sqrt(e^T Q_vv^-1 e / f), the root of its
    residual's quadratic form (chi-square with 2 degrees of freedom when f = 1, the sigma
    known), with f the others' variance factor when the group's sigma was estimated (as
    `normalised_residuals`: removing the observation takes exactly e^T Q_vv^-1 e from the
    square sum and tr(Q_vv) from the redundancy). NaN where the observation is uncontrolled.
    Returns (w (n,), degrees of freedom or inf)."""
    n = len(g.owner)
    w = np.full(n, np.nan)
    dof = np.inf if not estimated else float(max(redundancy - 2.0, 1.0))
    for i in range(n):
        q = g.qvv[i]
        if not (np.all(np.isfinite(g.r[i])) and np.min(np.linalg.eigvalsh(q)) >= MIN_ROW_REDUNDANCY):
            continue
        t = float(g.e[i] @ np.linalg.solve(q, g.e[i]))
        f = 1.0
        if estimated:
            rest = redundancy - float(np.trace(q))
            f = (omega - t) / max(rest, 1.0) if rest >= MIN_REDUNDANCY else 1.0
            f = max(f, 0.1)
        w[i] = np.sqrt(max(t, 0.0) / f)
    return w, dof


def critical_value_2d(alpha: float, dof: float) -> float:
    """Critical value of `normalised_markers`' w at significance alpha: the root of the
    chi-square (2 degrees of freedom) quantile for known sigma, of 2 F(2, dof) when the
    group's sigma was estimated."""
    from scipy import stats

    if not np.isfinite(dof):
        return float(np.sqrt(stats.chi2.ppf(1.0 - alpha, 2)))
    return float(np.sqrt(2.0 * stats.f.ppf(1.0 - alpha, 2, max(dof, 1.0))))


def critical_value(alpha: float, dof: float) -> float:
    """Two-sided critical value of a normalised residual at significance alpha: the normal
    quantile (Baarda) for known sigma, Student's t with dof degrees of freedom (Pope's tau)
    when the group's sigma was estimated."""
    from scipy import stats

    if not np.isfinite(dof):
        return float(stats.norm.ppf(1.0 - alpha / 2.0))
    return float(stats.t.ppf(1.0 - alpha / 2.0, max(dof, 1.0)))
