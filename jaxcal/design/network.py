"""Predicted accuracy of a planned UAV block as a smooth function of the plan (pre-analysis).

For a planned block (a simulator `Scenario`), the a-priori posterior covariance of the
adjustment at the true geometry is (J^T W J)^-1, with J the Jacobian of the reprojections
(image noise sigma_px) and of the control (GCP survey sigmas, camera-position priors) over
poses, free intrinsics and points. It depends on the plan only: no noise, no solve. Here it is
written as a JAX function of continuous plan variables (`VARIABLES`), so `jax.grad` gives its
derivative: reverse-mode through the Jacobians, the Schur complement and the Cholesky solves,
i.e. the implicit derivative d(N^-1) = -N^-1 dN N^-1 of the normal equations N.

Structure held fixed while the variables move (one compile per structure):
- the stations: their number and horizontal positions are those of the initial plan. Changing
  `height_m` at fixed stations changes the footprint and so the overlaps (the flight planner's
  trade at a fixed image count); `design_for` turns the result back into a `BlockDesign` whose
  overlaps give exactly these stations, so `jaxcal simulate` flies the designed plan.
- the tie points: the simulator's candidates (same draws; their area follows the footprint).
- which images see which point is *soft*: every image-point pair is a potential observation
  with weight detect_prob x (smooth in-frame indicator, edge width `EDGE_PX`), so the objective
  stays differentiable as points enter and leave the frames. The simulator draws detections
  and drops tracks shorter than min_track; the expected information used here is the mean of
  those draws' information (the predicted sigma of one draw scatters around it).

Check points are predicted as the simulator evaluates them: one tie point at each check point
(observed wherever visible, part of the network), its 3x3 covariance
V^-1 + V^-1 W^T Sigma_cam W V^-1 from the reduced camera system.

Conventions as in `jaxcal.sim.block`: world X east, Y north, Z up (m); poses cam_from_world;
pose increments (rotation, centre) p_cam = exp(dtheta) R_cw (X - C - dC).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..camera import get_model
from ..sim.block import BlockDesign, flight_plan
from ..sim.control import check_grid, gcp_layout, position_prior_sigma
from ..sim.dome import Scenario

EDGE_PX_FRACTION = 0.01
"""Width of the smooth frame edge as a fraction of the image width (55 px at 5472 px): a point
that far inside the frame counts 0.73, at the edge 0.5, that far outside 0.27."""

POINT_PRIOR_M = 1e4
"""A vanishing prior (sigma 10 km) on every point, so points nearly no image sees keep an
invertible 3x3 block; its effect on the predicted sigmas is below 1e-12 relative."""

VARIABLES = {
    "height_m": ("flying height of the main grid above the terrain base (m); stations stay, "
                 "overlaps follow", (40.0, 250.0)),
    "oblique_tilt_deg": ("tilt of the oblique images from nadir (deg)", (0.0, 55.0)),
    "second_height_m": ("height of the second grid (m)", (40.0, 300.0)),
    "tilt_deg": ("forward pitch of the whole flight (deg)", (0.0, 30.0)),
    "gcp_inset_m": ("distance of the outer GCPs from the block edge (m)", (0.0, 60.0)),
}
"""Continuous plan variables: name -> (meaning, default bounds)."""

OBJECTIVES = ("z_sigma_rms", "z_sigma_max", "xy_sigma_rms")
"""Check-point objectives (m); also "<param>_sigma" for a free intrinsic (e.g. k1_sigma)."""

_GROUP = {"nadir": 0, "oblique": 1, "cross": 2, "high": 3}


def supported_scenario(sc: Scenario) -> None:
    """ValueError unless the pre-analysis models this scenario's calibration mode."""
    if sc.calibration == "precal_prior":
        raise ValueError(f"scenario {sc.name!r}: calibration 'precal_prior' needs the lab "
                         "pre-calibration's covariance, which `jaxcal design` does not model yet; "
                         "use 'self' (self-calibration) or a held calibration ('precal_fixed', "
                         "'truth_fixed').")
    if sc.loss != "trivial":
        raise ValueError(f"scenario {sc.name!r}: loss {sc.loss!r}: the prediction is for least "
                         "squares (loss = \"trivial\").")


@dataclasses.dataclass(frozen=True, eq=False)
class Network:
    """The fixed structure of one planned block and its variables (host arrays, float64).

    names: varied variables, in the order of the vector `x`; x0: their initial values.
    Cameras (n): station_xy (n, 2), heading (n,) rad, group (n,) codes of _GROUP, alpha (n,)
    oblique tilt direction (rad, 0 for others), jitter_c (n, 3) m and jitter_R (n, 3, 3).
    Points: gcp_xy (g, 2) at gcp_inset0 and dgcp_dinset (g, 2); check_xy (c, 2); tie_unit (t, 2)
    in [-1, 1] (scaled by the tie area's half size, then rotated by the heading).
    free: indices of the free intrinsics in the model's order.
    """

    scenario: Scenario
    names: tuple[str, ...]
    x0: np.ndarray
    station_xy: np.ndarray
    heading: np.ndarray
    group: np.ndarray
    alpha: np.ndarray
    jitter_c: np.ndarray
    jitter_R: np.ndarray
    gcp_xy: np.ndarray
    dgcp_dinset: np.ndarray
    check_xy: np.ndarray
    tie_unit: np.ndarray
    intrinsics: np.ndarray
    free: np.ndarray
    free_names: tuple[str, ...]

    @property
    def design(self) -> BlockDesign:
        return self.scenario.design

    @property
    def num_images(self) -> int:
        return len(self.heading)

    def values(self, x) -> dict:
        """All plan values (the design's, with the varied ones from `x`)."""
        d = self.design
        v = {"height_m": d.height_m, "oblique_tilt_deg": d.oblique_tilt_deg,
             "second_height_m": d.second_height_m if d.second_height_m is not None else d.height_m,
             "tilt_deg": d.tilt_deg, "gcp_inset_m": d.gcp_inset_m}
        for i, n in enumerate(self.names):
            v[n] = x[i]
        return v


def build_network(sc: Scenario, names: tuple[str, ...]) -> Network:
    """The structure of `sc`'s block with `names` varied (ValueError for what cannot vary)."""
    supported_scenario(sc)
    d = sc.design
    bad = [n for n in names if n not in VARIABLES]
    if bad:
        raise ValueError(f"--vary {','.join(bad)}: unknown; the variables are {sorted(VARIABLES)}.")
    if len(set(names)) != len(names):
        raise ValueError(f"--vary {','.join(names)}: a variable is named twice.")
    if "oblique_tilt_deg" in names and not d.oblique_every:
        raise ValueError("the objective does not depend on oblique_tilt_deg: the plan has no oblique "
                         "images (set block.oblique_every, or enumerate --choices oblique_every=4).")
    if "second_height_m" in names and d.second_height_m is None:
        raise ValueError("the objective does not depend on second_height_m: the plan has no second "
                         "grid (set block.second_height_m).")
    if "gcp_inset_m" in names and (d.gcp_layout in ("none", "centre") or not sc.use_gcp):
        raise ValueError(f"the objective does not depend on gcp_inset_m: gcp_layout {d.gcp_layout!r}"
                         f"{'' if sc.use_gcp else ' with use_gcp = false'} has no outer GCPs.")
    centres, _, groups = flight_plan(d.replace(jitter_position_m=0.0, jitter_attitude_deg=0.0))
    heading = _headings(d, len(centres), groups)
    jit_c = np.zeros_like(centres)
    jit_R = np.tile(np.eye(3), (len(centres), 1, 1))
    if d.jitter_position_m > 0 or d.jitter_attitude_deg > 0:
        c1, R1, _ = flight_plan(d)
        c0, R0, _ = flight_plan(d.replace(jitter_position_m=0.0, jitter_attitude_deg=0.0))
        jit_c = c1 - c0
        jit_R = np.einsum("iba,ibc->iac", R0, R1)  # R1 = R0 @ jit_R
    alpha = np.zeros(len(centres))
    k = 0
    for i, g in enumerate(groups):
        if g == "oblique":
            alpha[i] = (k % 4) * np.pi / 2
            k += 1
    rng = np.random.default_rng([d.seed, 2])
    tie_unit = rng.uniform(-1.0, 1.0, (d.num_tie_points, 2))
    g0 = gcp_layout(d.gcp_layout, d.width_m, d.length_m, n=d.gcp_n, inset_m=d.gcp_inset_m)
    g1 = gcp_layout(d.gcp_layout, d.width_m, d.length_m, n=d.gcp_n, inset_m=d.gcp_inset_m + 1.0)
    m = get_model(sc.model)
    free_names = tuple(sc.free_names())
    x0 = np.array([_initial(d, n) for n in names], float)
    return Network(scenario=sc, names=tuple(names), x0=x0, station_xy=centres[:, :2].copy(),
                   heading=heading, group=np.array([_GROUP[g] for g in groups]), alpha=alpha,
                   jitter_c=jit_c, jitter_R=jit_R, gcp_xy=g0, dgcp_dinset=g1 - g0,
                   check_xy=check_grid(d.width_m, d.length_m, n_per_side=d.check_per_side),
                   tie_unit=tie_unit, intrinsics=d.camera.params(),
                   free=np.array([m.index(n) for n in free_names], dtype=np.int64),
                   free_names=free_names)


def _initial(d: BlockDesign, name: str) -> float:
    v = getattr(d, name)
    return float(d.height_m if v is None else v)


def _headings(d: BlockDesign, n: int, groups) -> np.ndarray:
    """Each image's flight heading (rad), recovered from the flight plan's nadir rotation."""
    _, R_wc, _ = flight_plan(d.replace(jitter_position_m=0.0, jitter_attitude_deg=0.0, tilt_deg=0.0,
                                       oblique_tilt_deg=0.0))
    y = -R_wc[:, :, 1]  # y_cam = -flight direction
    return np.arctan2(y[:, 1], y[:, 0])


# ----------------------------------------------------------------------------- geometry (JAX)


def _rot(axis_angle):
    """Rodrigues (3,) -> (3, 3), smooth at 0."""
    th2 = jnp.sum(axis_angle**2)
    th = jnp.sqrt(jnp.where(th2 > 1e-30, th2, 1.0))
    K = jnp.array([[0.0, -axis_angle[2], axis_angle[1]], [axis_angle[2], 0.0, -axis_angle[0]],
                   [-axis_angle[1], axis_angle[0], 0.0]])
    a = jnp.where(th2 > 1e-30, jnp.sin(th) / th, 1.0 - th2 / 6)
    b = jnp.where(th2 > 1e-30, (1 - jnp.cos(th)) / th2, 0.5 - th2 / 24)
    return jnp.eye(3) + a * K + b * K @ K


def _tilt(tilt_rad, direction_rad):
    """jnp version of `sim.block.tilt_in_camera`."""
    u = jnp.array([jnp.sin(direction_rad), -jnp.cos(direction_rad), 0.0])
    axis = jnp.cross(jnp.array([0.0, 0.0, 1.0]), u)
    return _rot(axis * tilt_rad)


def _nadir(heading):
    d = jnp.array([jnp.cos(heading), jnp.sin(heading), 0.0])
    y_c = -d
    z_c = jnp.array([0.0, 0.0, -1.0])
    return jnp.stack([jnp.cross(y_c, z_c), y_c, z_c], axis=1)


def _terrain(t, xy):
    x, y = xy[:, 0], xy[:, 1]
    z = jnp.full(x.shape, float(t.base_m))
    if t.kind == "plane":
        z = z + t.slope_x * x + t.slope_y * y
    elif t.kind == "undulating":
        k = 2 * math.pi / t.wavelength_m
        z = z + t.amplitude_m * jnp.sin(k * x) * jnp.cos(k * y)
    return jnp.column_stack([xy, z])


def geometry(net: Network, x):
    """(R_wc (n, 3, 3), centres (n, 3), points (g + c + t, 3): GCPs, check points, tie points)
    of the plan at variables `x` (d,). Equals `sim.block.simulate_block`'s truth for the
    design `design_for(net, x)` (tests/design/test_network.py)."""
    d = net.design
    v = net.values(x)
    cam = d.camera
    z0 = d.terrain.base_m
    grp = jnp.asarray(net.group)
    h = v["height_m"]
    z = jnp.where(grp == 3, z0 + v["second_height_m"], z0 + h)
    C = jnp.column_stack([jnp.asarray(net.station_xy), z]) + jnp.asarray(net.jitter_c)
    pitch = _tilt(jnp.deg2rad(v["tilt_deg"]), 0.0)
    obl_t = jnp.deg2rad(v["oblique_tilt_deg"])

    def one(hd, g, a):
        N = _nadir(hd)
        return jnp.where(g == 1, N @ _tilt(obl_t, a), N @ pitch)

    R = jax.vmap(one)(jnp.asarray(net.heading), grp, jnp.asarray(net.alpha))
    R = R @ jnp.asarray(net.jitter_R)
    # tie-point area follows the main grid's footprint (simulate_block's coverage margin)
    f = cam.focal_px
    fp_across, fp_along = h * cam.width_px / f, h * cam.height_px / f
    half = jnp.stack([d.width_m / 2 + d.coverage_margin * fp_along,
                      d.length_m / 2 + d.coverage_margin * fp_across])
    c, s = math.cos(math.radians(d.heading_deg)), math.sin(math.radians(d.heading_deg))
    rot2 = jnp.array([[c, -s], [s, c]])
    tie_xy = (jnp.asarray(net.tie_unit) * half) @ rot2.T
    gcp_xy = (jnp.asarray(net.gcp_xy) + (v["gcp_inset_m"] - d.gcp_inset_m) * jnp.asarray(net.dgcp_dinset)) @ rot2.T
    chk_xy = jnp.asarray(net.check_xy) @ rot2.T
    pts = jnp.concatenate([_terrain(d.terrain, gcp_xy), _terrain(d.terrain, chk_xy),
                           _terrain(d.terrain, tie_xy)])
    return R, C, pts


# ----------------------------------------------------------------------------- prediction


def visibility_weight(net: Network, uv, pc):
    """Smooth in-frame weight (n, p) in [0, 1] of pixels uv (n, p, 2) of camera points pc."""
    d = net.design
    cam = d.camera
    tau = EDGE_PX_FRACTION * cam.width_px
    m = d.margin_px
    u, v = uv[..., 0], uv[..., 1]
    edges = jnp.stack([u - m, cam.width_px - m - u, v - m, cam.height_px - m - v], -1)
    w = jnp.prod(jax.nn.sigmoid(edges / tau), -1)
    r_max = 0.5 * math.hypot(cam.width_px, cam.height_px) / cam.focal_px
    r = jnp.sqrt(jnp.sum((pc[..., :2] / pc[..., 2:3]) ** 2, -1))
    return w * jax.nn.sigmoid((1.15 * r_max - r) / (0.01 * r_max))


def _pair_jacobians(net: Network, R_wc, C, X):
    """Per image-point pair: pixels (n, p, 2), camera points (n, p, 3), d uv / d (dtheta, dC)
    (n, p, 2, 6), d uv / d free intrinsics (n, p, 2, k), d uv / d X (n, p, 2, 3), and a mask
    of pairs in front of the camera and inside the lens' domain (n, p)."""
    model = get_model(net.scenario.model)
    p_true = jnp.asarray(net.intrinsics)
    free = jnp.asarray(net.free)
    cam = net.design.camera
    r_lim = 2.0 * 0.5 * math.hypot(cam.width_px, cam.height_px) / cam.focal_px
    R_cw = jnp.transpose(R_wc, (0, 2, 1))

    def project(R, Ci, dth, dC, k, Xp):
        pc = _rot(dth) @ (R @ (Xp - Ci - dC))
        params = p_true.at[free].set(k) if free.size else p_true
        return model.project(params, pc)[0], pc

    def one(R, Ci, Xp):
        pc0 = R @ (Xp - Ci)
        zc = pc0[2]
        ok = (zc > 1e-3) & (jnp.hypot(pc0[0], pc0[1]) < r_lim * jnp.maximum(zc, 1e-3))
        # a harmless stand-in point on the axis for pairs outside the lens' domain (weight 0)
        Xs = jnp.where(ok, Xp, Ci + R.T @ jnp.array([0.0, 0.0, 50.0]))
        k0 = p_true[free] if free.size else jnp.zeros(0)
        z3 = jnp.zeros(3)
        fn = lambda dth, dC, k, Xq: project(R, Ci, dth, dC, k, Xq)[0]  # noqa: E731
        Jth, JC, Jk, JX = jax.jacfwd(fn, argnums=(0, 1, 2, 3))(z3, z3, k0, Xs)
        uv, pc = project(R, Ci, z3, z3, k0, Xs)
        return uv, pc, jnp.concatenate([Jth, JC], -1), Jk, JX, ok

    f = jax.vmap(jax.vmap(one, in_axes=(None, None, 0)), in_axes=(0, 0, None))
    return f(R_cw, C, X)


def predict(net: Network, x, *, weights=None):
    """Predicted covariances at plan variables `x`.

    weights: optional (n, p) observation weights in [0, 1] replacing the soft visibility
        (e.g. the simulator's actual detections, for tests).
    Returns a dict of jnp arrays: check_cov (c, 3, 3) m^2, intrinsic_cov (k, k), camera_cov
    (6n + k, 6n + k) (order: per image dtheta (rad), dC (m); then the free intrinsics), and
    weights (n, p). Non-finite values mean a singular network (see `check_datum`).
    """
    sc = net.scenario
    d = sc.design
    R_wc, C, X = geometry(net, x)
    uv, pc, Jc, Jk, JX, ok = _pair_jacobians(net, R_wc, C, X)
    n, p = uv.shape[:2]
    g, c = len(net.gcp_xy), len(net.check_xy)
    if weights is None:
        w = visibility_weight(net, uv, jnp.where(ok[..., None], pc, jnp.array([0.0, 0.0, 1.0]))) * ok
        det = jnp.concatenate([jnp.ones(g + c), jnp.full(p - g - c, d.detect_prob)])
        w = w * det[None, :]
    else:
        w = jnp.asarray(weights, float) * ok
    om = w / sc.noise.sigma_px**2
    k = Jk.shape[-1]
    U = jnp.einsum("npra,np,nprb->nab", Jc, om, Jc)
    sig = position_prior_sigma(n, sc.noise.position_sigma_m)
    pos_info = np.where(np.isfinite(sig), 1.0 / sig**2, 0.0)
    U = U.at[:, 3:, 3:].add(jax.vmap(jnp.diag)(jnp.asarray(pos_info)))
    Uck = jnp.einsum("npra,np,nprb->nab", Jc, om, Jk)
    Ukk = jnp.einsum("npra,np,nprb->ab", Jk, om, Jk)
    V = jnp.einsum("npra,np,nprb->pab", JX, om, JX) + jnp.eye(3) / POINT_PRIOR_M**2
    if sc.use_gcp and g:
        gs = np.asarray(sc.noise.gcp_sigma_m, float)
        V = V.at[:g].add(jnp.diag(1.0 / gs**2))
    Wc = jnp.einsum("npra,np,nprb->pnab", Jc, om, JX).reshape(p, 6 * n, 3)
    Wk = jnp.einsum("npra,np,nprb->pab", Jk, om, JX)
    Wf = jnp.concatenate([Wc, Wk], 1)  # (p, 6n + k, 3)
    nc = 6 * n + k
    A = jnp.zeros((nc, nc))
    idx = jnp.arange(6 * n).reshape(n, 6)
    A = A.at[idx[:, :, None], idx[:, None, :]].set(U)
    A = A.at[:6 * n, 6 * n:].set(Uck.reshape(6 * n, k))
    A = A.at[6 * n:, :6 * n].set(Uck.reshape(6 * n, k).T)
    A = A.at[6 * n:, 6 * n:].set(Ukk)
    Vinv = jnp.linalg.inv(V)
    WV = jnp.einsum("pia,pab->pib", Wf, Vinv)
    S = A - jnp.einsum("pia,pja->ij", WV, Wf)
    S = 0.5 * (S + S.T)
    # scale to unit diagonal before the Cholesky (radians, metres and intrinsics differ by 1e6)
    s = 1.0 / jnp.sqrt(jnp.diag(S))
    L = jnp.linalg.cholesky(S * s[:, None] * s[None, :])
    chk = slice(g, g + c)
    B = WV[chk].transpose(1, 0, 2).reshape(nc, 3 * c) * s[:, None]
    Y = jax.scipy.linalg.solve_triangular(L, B, lower=True)
    Q = (Y.T @ Y).reshape(c, 3, c, 3)
    check_cov = Vinv[chk] + jnp.einsum("cacb->cab", Q)
    Linv = jax.scipy.linalg.solve_triangular(L, jnp.eye(nc), lower=True)
    cam_cov = (Linv.T @ Linv) * s[:, None] * s[None, :]
    return {"check_cov": check_cov, "intrinsic_cov": cam_cov[6 * n:, 6 * n:], "camera_cov": cam_cov,
            "weights": w}


def objective_value(name: str, net: Network, pred: dict):
    """The scalar objective `name` (m, or the parameter's unit) of a `predict` result."""
    cov = pred["check_cov"]
    if name == "z_sigma_rms":
        return jnp.sqrt(jnp.mean(cov[:, 2, 2]))
    if name == "z_sigma_max":
        return jnp.sqrt(jnp.max(cov[:, 2, 2]))
    if name == "xy_sigma_rms":
        return jnp.sqrt(jnp.mean(cov[:, 0, 0] + cov[:, 1, 1]))
    param = name[:-len("_sigma")]
    i = net.free_names.index(param)
    return jnp.sqrt(pred["intrinsic_cov"][i, i])


def check_objective(name: str, net: Network) -> None:
    """ValueError for an unknown objective or one on a held intrinsic."""
    if name in OBJECTIVES:
        return
    if name.endswith("_sigma"):
        param = name[:-len("_sigma")]
        if param in net.free_names:
            return
        if param in get_model(net.scenario.model).param_names:
            raise ValueError(f"--objective {name}: {param} is held in scenario {net.scenario.name!r} "
                             f"(free: {list(net.free_names) or 'none'}); its sigma is zero.")
    raise ValueError(f"--objective {name!r} is unknown; use one of {list(OBJECTIVES)} or "
                     f"<param>_sigma for a free intrinsic ({', '.join(n + '_sigma' for n in net.free_names) or 'none free'}).")


def check_datum(net: Network) -> None:
    """ValueError with the solver's datum message when the plan's control fixes no datum."""
    sc = net.scenario
    n_g = len(net.gcp_xy) if sc.use_gcp else 0
    has_pos = sc.noise.position_sigma_m is not None
    if n_g < 3 and not has_pos:
        raise ValueError(
            f"scenario {sc.name!r}: the datum is undefined (as Gauge.controlled() in the solver "
            f"would say): {n_g} GCPs and no camera-position priors leave the similarity free. Add "
            ">= 3 non-collinear GCPs (block.gcp_layout) or camera-position priors "
            "(noise.position_sigma_m).")


# ----------------------------------------------------------------------------- back to a design


def design_for(net: Network, x) -> BlockDesign:
    """A `BlockDesign` that flies the network's stations at variables `x`: the varied values,
    and overlaps that give the same station counts at the new height(s) (ValueError if no
    overlap in [0, 0.95) does)."""
    d = net.design
    v = {n: float(x[i]) for i, n in enumerate(net.names)}
    new = d.replace(**{k: val for k, val in v.items()})
    if "height_m" in v or "second_height_m" in v:
        fo, so = _overlaps_for_stations(d, new)
        new = new.replace(forward_overlap=fo, side_overlap=so)
    return new


def _counts(width, length, spacing_along, spacing_across):
    n_lines = max(1, int(np.ceil(length / spacing_across - 1e-9)) + 1)
    n_st = max(2, int(np.ceil(width / spacing_along - 1e-9)) + 1)
    return n_st, n_lines


def _overlaps_for_stations(old: BlockDesign, new: BlockDesign) -> tuple[float, float]:
    """Forward and side overlap at `new`'s height giving `old`'s station counts."""
    cam = old.camera
    fa0, fl0 = cam.footprint_m(old.height_m)
    n_st, n_lines = _counts(old.width_m, old.length_m, (1 - old.forward_overlap) * fl0,
                            (1 - old.side_overlap) * fa0)
    fa, fl = cam.footprint_m(new.height_m)
    # any spacing with ceil(width / spacing) = n_st - 1 keeps the stations (linspace): the middle
    sp_along = old.width_m / (n_st - 1.5) if n_st > 2 else old.width_m * 1.5
    sp_across = old.length_m / (n_lines - 1.5) if n_lines > 2 else max(old.length_m * 1.5, 1e-9)
    fo, so = 1 - sp_along / fl, 1 - sp_across / fa
    for name, o in (("forward", fo), ("side", so)):
        if not 0 <= o < 0.95:
            raise ValueError(f"height {new.height_m:.1f} m: the initial plan's stations need a {name} "
                             f"overlap of {o:.2f} there, outside [0, 0.95); narrow the height bounds.")
    return float(fo), float(so)


def height_bounds(net: Network) -> tuple[float, float]:
    """Main-grid heights (m) at which the initial stations keep overlaps in [0, 0.95)."""
    d = net.design
    cam = d.camera
    fa0, fl0 = cam.footprint_m(d.height_m)
    n_st, n_lines = _counts(d.width_m, d.length_m, (1 - d.forward_overlap) * fl0, (1 - d.side_overlap) * fa0)
    sp_along = d.width_m / (n_st - 1.5) if n_st > 2 else d.width_m * 1.5
    sp_across = d.length_m / (n_lines - 1.5) if n_lines > 2 else d.length_m * 1.5
    per_m_along, per_m_across = cam.height_px / cam.focal_px, cam.width_px / cam.focal_px
    lo = max(sp_along / per_m_along, sp_across / per_m_across) * (1 + 1e-6)
    hi = min(sp_along / (0.05 * per_m_along), sp_across / (0.05 * per_m_across)) * (1 - 1e-6)
    return float(lo), float(hi)


__all__ = ["Network", "build_network", "geometry", "predict", "objective_value", "design_for",
           "check_objective", "check_datum", "height_bounds", "VARIABLES", "OBJECTIVES"]
