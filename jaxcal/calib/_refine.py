"""Refinement of a planar-target calibration: board points fixed, one pose per view, one
intrinsic group.

Two engines share one interface (`refine(...) -> Refined`):

* ``"ba"``: the jaxcal bundle adjuster, `jaxcal.ba.solve` on a BundleProblem whose points are
  the board corners held fixed (``Refine(points=False)``, ``Gauge.controlled()``: the fixed
  points are the datum).
* ``"dense"``: a small dense Levenberg-Marquardt in this module (jacfwd Jacobian, Marquardt
  damping, numpy normal equations), used for pose-only resection (hold-out validation) and as
  the fallback while ``jaxcal.ba.solve`` is unavailable.

Both report the covariance as OpenCV's calibrateCameraExtended does:
sigma0^2 = sum r^2 / (n_residuals - n_free) with n_free = free intrinsics + 6 per view, and
Cov = sigma0^2 (J^T J)^-1 over all free parameters, intrinsic block taken.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..camera import cam_from_img, get_model, img_from_cam
from ..geometry import so3


@dataclasses.dataclass
class Refined:
    params: np.ndarray  # (num_params,)
    rotation: np.ndarray  # (n_img, 3, 3) cam_from_board
    translation: np.ndarray  # (n_img, 3)
    residuals: np.ndarray  # (n_obs, 2) projected - observed, px (unweighted)
    covariance: np.ndarray | None  # (num_params, num_params), zero rows/cols for fixed
    sigma0: float
    iterations: int
    termination: str
    solve_time_s: float
    compile_time_s: float
    engine: str


# ----------------------------------------------------------------------------- projections


def _bucket(n: int, step: int) -> int:
    return max(step, -(-n // step) * step)


@functools.partial(jax.jit, static_argnums=0)
def _project(model, params, rotation, translation, points, obs_image):
    pc = jnp.einsum("nij,nj->ni", rotation[obs_image], points) + translation[obs_image]
    uv, valid = img_from_cam(model, params, pc)
    return uv, valid


def _padded_views(rotation, translation, points, obs_image):
    """Poses padded to a multiple of 16 views (identity rotation, board 1 m ahead) and
    observations to a multiple of 1024 (point at the origin, image 0), so that sessions of
    similar size share one compilation. Returns R (P, 3, 3), t (P, 3), points (M, 3), image (M,)."""
    n_img, n = len(rotation), len(points)
    P, M = _bucket(n_img, 16), _bucket(n, 1024)
    R = np.tile(np.eye(3), (P, 1, 1))
    R[:n_img] = rotation
    t = np.zeros((P, 3))
    t[:, 2] = 1.0
    t[:n_img] = translation
    pts = np.zeros((M, 3))
    pts[:n] = points
    oi = np.zeros(M, np.int32)
    oi[:n] = obs_image
    return R, t, pts, oi


def project_views(model, params, rotation, translation, points, obs_image):
    """Pixels (n_obs, 2) and validity of board `points` (n_obs, 3) seen from poses
    cam_from_board (`rotation` (n_img, 3, 3), `translation` (n_img, 3)). Inputs are padded to
    shared sizes (views: multiple of 16, observations: of 1024) to limit recompilation."""
    n = len(points)
    R, t, pts, oi = _padded_views(rotation, translation, points, obs_image)
    uv, valid = _project(get_model(model), jnp.asarray(params, jnp.float64), jnp.asarray(R),
                         jnp.asarray(t), jnp.asarray(pts), jnp.asarray(oi))
    return np.asarray(uv)[:n], np.asarray(valid)[:n]


_unproject_jit = jax.jit(cam_from_img, static_argnums=0)


def unproject(model, params, pixels) -> np.ndarray:
    """`cam_from_img` for many pixels, jitted; inputs padded to a power of two (>= 64) so
    that views with different point counts share a compilation."""
    pixels = np.asarray(pixels, np.float64).reshape(-1, 2)
    n = len(pixels)
    size = max(64, 1 << max(n - 1, 1).bit_length())
    pad = np.zeros((size, 2))
    pad[:n] = pixels
    if n:
        pad[n:] = pixels[0]
    out = _unproject_jit(get_model(model), jnp.asarray(params, jnp.float64), jnp.asarray(pad))
    return np.asarray(out)[:n]


# ----------------------------------------------------------------------------- dense engine


def _residual_fn(model):
    def f(dparams, dtheta, dt, base, R0, t0, points, obs_image, obs, w):
        params = base + dparams
        R = so3.exp(dtheta) @ R0  # left increment about the current rotation
        t = t0 + dt
        pc = jnp.einsum("nij,nj->ni", R[obs_image], points) + t[obs_image]
        uv, valid = img_from_cam(model, params, pc)
        return ((uv - obs) * (w * valid)[:, None]).ravel()

    return f


@functools.partial(jax.jit, static_argnums=0)
def _linearize(model, base, R0, t0, points, obs_image, obs, w):
    # Jacobian over every intrinsic (free columns are picked on the host), so that the
    # compilation depends only on the padded shapes, not on which parameters are fixed.
    f = _residual_fn(model)
    n_img = R0.shape[0]
    z = (jnp.zeros_like(base), jnp.zeros((n_img, 3), base.dtype), jnp.zeros((n_img, 3), base.dtype))
    args = (base, R0, t0, points, obs_image, obs, w)
    r = f(*z, *args)
    Ji, Jr, Jt = jax.jacfwd(f, argnums=(0, 1, 2))(*z, *args)
    m = r.shape[0]
    # column order: intrinsics, then per image (rotation 3, translation 3)
    Jp = jnp.concatenate([Jr.reshape(m, n_img, 3), Jt.reshape(m, n_img, 3)], -1).reshape(m, -1)
    return r, jnp.concatenate([Ji, Jp], 1)


@functools.partial(jax.jit, static_argnums=0)
def _cost_at(model, step_i, step_r, step_t, base, R0, t0, points, obs_image, obs, w):
    r = _residual_fn(model)(step_i, step_r, step_t, base, R0, t0, points, obs_image, obs, w)
    return jnp.sum(r * r)


def refine_dense(model, params0, rotation0, translation0, points, obs_image, obs_pixels, *,
                 free=None, weights=None, max_steps: int = 100, covariance: bool = True) -> Refined:
    """Dense LM over free intrinsics and all poses (board points fixed).

    free: boolean mask (num_params,) of intrinsics to refine (None: all). weights: (n_obs,)
    residual weights (1 / sigma_px; None: 1; 0 leaves an observation out, and a view with
    no weighted observation keeps its pose). Views are padded to a multiple of 16 and
    observations to a multiple of 1024 (zero weight), so sessions of similar size share one
    compilation.
    """
    model = get_model(model)
    t_start = time.perf_counter()
    free = np.ones(model.num_params, bool) if free is None else np.asarray(free, bool)
    n_img, n_obs = len(rotation0), len(obs_pixels)
    Rp, tp, pts, oi = _padded_views(rotation0, translation0, points, obs_image)
    P, M = len(Rp), len(pts)
    obs = np.zeros((M, 2))
    obs[:n_obs] = obs_pixels
    w = np.zeros(M)
    w[:n_obs] = 1.0 if weights is None else np.asarray(weights, np.float64)
    base = jnp.asarray(params0, jnp.float64)
    R, t = jnp.asarray(Rp), jnp.asarray(tp)
    pts, oi, obs, w = (jnp.asarray(a) for a in (pts, oi, obs, w))
    # columns actually estimated: free intrinsics and the poses of real views with weight
    # (a held-out view has weight 0: its pose is not estimated and it adds no conditions)
    weighted = np.asarray(w)[:n_obs] > 0
    seen = np.bincount(np.asarray(obs_image)[weighted], minlength=P) > 0
    cols = np.concatenate([free, np.repeat((np.arange(P) < n_img) & seen, 6)])
    n_free_i = int(free.sum())
    lam = 1e-4
    termination, it = "max_steps", 0
    r, J = _linearize(model, base, R, t, pts, oi, obs, w)
    cost = float(jnp.sum(r * r))
    compile_time = time.perf_counter() - t_start
    for it in range(1, max_steps + 1):
        Jn, rn = np.asarray(J)[:, cols], np.asarray(r)
        A = Jn.T @ Jn
        g = Jn.T @ rn
        D = np.clip(np.diag(A), 1e-12, None)
        accepted = False
        for _ in range(20):
            try:
                dx = -np.linalg.solve(A + lam * np.diag(D), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            full = np.zeros(len(cols))
            full[cols] = dx
            di = full[: model.num_params]
            dp = full[model.num_params :].reshape(P, 6)
            new_cost = float(_cost_at(model, jnp.asarray(di), jnp.asarray(dp[:, :3]),
                                      jnp.asarray(dp[:, 3:]), base, R, t, pts, oi, obs, w))
            predicted = -(g @ dx) * 2 - dx @ A @ dx
            if np.isfinite(new_cost) and new_cost < cost:
                accepted = True
                break
            lam *= 10
        if not accepted:
            termination = "converged"
            break
        base = base + jnp.asarray(di)
        R = so3.exp(jnp.asarray(dp[:, :3])) @ R
        t = t + jnp.asarray(dp[:, 3:])
        rel = (cost - new_cost) / max(cost, np.finfo(np.float64).tiny)
        ratio = (cost - new_cost) / max(predicted, np.finfo(np.float64).tiny)
        lam = max(lam * (0.3 if ratio > 0.75 else 1.0), 1e-12)
        cost = new_cost
        r, J = _linearize(model, base, R, t, pts, oi, obs, w)
        if rel < 1e-14 or np.max(np.abs(dx)) < 1e-13:
            termination = "converged"
            break
    params = np.asarray(base)
    Rn, tn = np.asarray(R)[:n_img], np.asarray(t)[:n_img]
    uv, _ = project_views(model, params, Rn, tn, np.asarray(points), np.asarray(obs_image))
    res = uv - np.asarray(obs_pixels)
    cov, sigma0 = None, float("nan")
    n_res = 2 * int(weighted.sum())
    n_par = n_free_i + 6 * int(seen[:n_img].sum())
    if n_res > n_par:
        rn = np.asarray(r)
        sigma0 = float(np.sqrt(rn @ rn / (n_res - n_par)))
    if covariance and n_res > n_par:
        Jn = np.asarray(J)[:, cols]
        full_cov = np.linalg.pinv(Jn.T @ Jn) * sigma0**2
        cov = np.zeros((model.num_params, model.num_params))
        idx = np.flatnonzero(free)
        cov[np.ix_(idx, idx)] = full_cov[:n_free_i, :n_free_i]
    return Refined(params, Rn, tn, res, cov, sigma0, it, termination,
                   time.perf_counter() - t_start - compile_time, compile_time, "dense")


# ----------------------------------------------------------------------------- BA engine

BA_FTOL = 1e-10  # tighter than the BA default: a calibration is tiny and should match cv2 closely


def refine_ba(model, params0, rotation0, translation0, points, obs_image, obs_pixels, *,
              free=None, weights=None, max_steps: int = 100, covariance: bool = True,
              image_names=None, size=None) -> Refined:
    """The same refinement through `jaxcal.ba.solve` (board points fixed, controlled gauge)."""
    from .. import ba

    model = get_model(model)
    free = np.ones(model.num_params, bool) if free is None else np.asarray(free, bool)
    names = tuple(n for n, f in zip(model.param_names, free) if f)
    n_img = len(rotation0)
    # Points: one per observation row would duplicate; the board's distinct points are enough
    # (several views see the same corner id), but a per-observation copy keeps indices simple
    # and all points are fixed anyway.
    quat = np.asarray(so3.quat_from_matrix(jnp.asarray(rotation0)))
    w = np.ones(len(obs_pixels)) if weights is None else np.asarray(weights, np.float64)
    # weight 0 (a held-out view): infinite sigma, no information; such a view's pose is held
    # (a mask in the solver's data: the same compile as with every view in)
    held = np.flatnonzero(np.bincount(np.asarray(obs_image), weights=(w > 0).astype(float),
                                      minlength=n_img) == 0)
    uniq, inverse = np.unique(np.round(np.asarray(points), 12), axis=0, return_inverse=True)
    problem = ba.BundleProblem(
        model=model.name,
        intrinsics=np.asarray(params0, np.float64)[None],
        image_camera=np.zeros(n_img, np.int64),
        quat_wxyz=quat,
        translation=np.asarray(translation0, np.float64),
        points=uniq.astype(np.float64),
        obs_pixels=np.asarray(obs_pixels, np.float64),
        obs_image=np.asarray(obs_image, np.int64),
        obs_point=np.asarray(inverse, np.int64).ravel(),
        obs_sigma_px=np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), np.inf),
        image_names=tuple(image_names) if image_names is not None else None,
        camera_sizes=None if size is None else np.array([size], np.int64),
    )
    result = ba.solve(problem, refine=ba.Refine(intrinsics=names, points=False,
                                                fixed_images=tuple(int(i) for i in held)),
                      gauge=ba.Gauge.controlled(),
                      options=ba.SolveOptions(max_steps=max_steps, ftol=BA_FTOL, covariance=covariance),
                      throw=False)
    out = result.problem
    params = np.asarray(out.intrinsics[0], np.float64)
    R = np.asarray(so3.matrix_from_quat(jnp.asarray(out.quat_wxyz)))
    t = np.asarray(out.translation, np.float64)
    uv, _ = project_views(model, params, R, t, points, obs_image)
    res = uv - np.asarray(obs_pixels)
    s = result.summary
    cov = None
    if covariance and result.intrinsics_report:
        rep = result.intrinsics_report[0]
        rnames = list(rep["names"])
        sig = np.asarray(rep["sigma"], np.float64)
        corr = np.asarray(rep["correlation"], np.float64)
        cov = np.zeros((model.num_params, model.num_params))
        idx = [model.index(n) for n in rnames]
        cov[np.ix_(idx, idx)] = corr * np.outer(sig, sig)
    return Refined(params, R, t, res, cov, float("nan") if s.sigma0 is None else float(s.sigma0),
                   int(s.iterations), str(s.termination), float(s.solve_time_s),
                   float(s.compile_time_s), "ba")


def refine(engine: str, *args, **kwargs) -> Refined:
    """Dispatch to `refine_ba` ("ba" or "auto") or `refine_dense` ("dense")."""
    if engine in ("auto", "ba"):
        return refine_ba(*args, **kwargs)
    if engine == "dense":
        kwargs.pop("image_names", None)
        kwargs.pop("size", None)
        return refine_dense(*args, **kwargs)
    raise ValueError(f"refine(engine={engine!r}) must be 'auto', 'ba' or 'dense'.")
