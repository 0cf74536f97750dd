"""Pure residual kernels of the bundle adjustment (one observation at a time; callers vmap).

Conventions
* Reprojection residual r = (img_from_cam(theta, R X + t) - pixel) / sigma_px (2-vector).
* Robust losses follow Ceres: cost = 0.5 * rho(s), s = |r|^2, with scale a (sigma-scaled px):
  trivial rho = s; huber rho = s (s <= a^2), 2 a sqrt(s) - a^2; cauchy rho = a^2 log(1 + s/a^2);
  soft_l1 rho = 2 a^2 (sqrt(1 + s/a^2) - 1). The cost residual (residual_fn, what the trust
  region's acceptance compares) is e = sqrt(rho(s)/s) r, whose squared norm is rho(s), so
  optimistix's 0.5 |e|^2 is exactly the Ceres cost.
* The linear model (normal equations, predicted reduction, covariance) uses Ceres's corrector
  (Triggs et al. 2000, sec. 4.3; ceres/internal/corrector.cc), not the Jacobian of e:
  r_c = sqrt(rho')/(1 - alpha) r, J_c = sqrt(rho') (I - alpha/s r r^T) J with
  alpha = 1 - sqrt(1 + 2 s rho''/rho') when rho'' > 0 and s > 0, else alpha = 0 (always so for
  huber/cauchy/soft_l1). J_c^T r_c = rho' J^T r is the exact gradient of 0.5 rho. The exact
  Jacobian of sqrt(rho/s) r gives a different Gauss-Newton model (tangential curvature rho/s
  instead of rho': outliers weighted far more), with which Cauchy ran points off to
  infinity and stalled in much worse minima (the robust-loss tests show it).
* Rotations are solved on an angle-axis increment omega about the starting rotation R0:
  R = exp(omega) R0, so dR X / d omega = -[R X]_x J_l(omega) (left Jacobian of SO(3)).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..geometry import so3


def rho_over_s(loss: str, s, a):
    """rho(s)/s for the robust loss (1 at s = 0); finite everywhere, smooth where rho is."""
    if loss == "trivial":
        return jnp.ones_like(s)
    a2 = a * a
    if loss == "huber":
        s_safe = jnp.maximum(s, a2)  # safe where: untaken branch finite
        return jnp.where(s <= a2, 1.0, (2 * a * jnp.sqrt(s_safe) - a2) / s_safe)
    if loss == "cauchy":
        x = s / a2
        small = x < 1e-8
        x_safe = jnp.where(small, 1.0, x)
        return jnp.where(small, 1.0 - 0.5 * x, jnp.log1p(x_safe) / x_safe)
    if loss == "soft_l1":
        return 2.0 / (jnp.sqrt(1.0 + s / a2) + 1.0)
    raise ValueError(f"Unknown loss {loss!r}; expected trivial, huber, cauchy or soft_l1.")


def rho(loss: str, s, a):
    """The Ceres robust loss rho(s) (cost = 0.5 * rho(s))."""
    return rho_over_s(loss, s, a) * s


def rho_derivatives(loss: str, s, a):
    """(rho'(s), rho''(s)) of the robust loss, as Ceres's LossFunction::Evaluate."""
    one = jnp.ones_like(s)
    if loss == "trivial":
        return one, jnp.zeros_like(s)
    a2 = a * a
    if loss == "huber":
        s_safe = jnp.maximum(s, a2)
        r1 = a / jnp.sqrt(s_safe)
        inlier = s <= a2
        return jnp.where(inlier, 1.0, r1), jnp.where(inlier, 0.0, -r1 / (2.0 * s_safe))
    if loss == "cauchy":
        inv = 1.0 / (1.0 + s / a2)
        return inv, -inv * inv / a2
    if loss == "soft_l1":
        tot = 1.0 + s / a2
        r1 = 1.0 / jnp.sqrt(tot)
        return r1, -0.5 * r1 / (a2 * tot)
    raise ValueError(f"Unknown loss {loss!r}; expected trivial, huber, cauchy or soft_l1.")


def corrector(loss: str, a, r, robust=None):
    """Ceres's Corrector for residual r (k,): (r_c, A) with r_c the corrected residual and
    A (k, k) the matrix applied to the residual's Jacobian, J_c = A J. robust: None or a
    scalar flag; 0 takes the observation out of the loss (r_c = r, A = I)."""
    s = jnp.sum(r * r)
    r1, r2 = rho_derivatives(loss, s, a)
    if robust is not None:
        on = robust > 0
        r1, r2 = jnp.where(on, r1, 1.0), jnp.where(on, r2, 0.0)
    sqrt_r1 = jnp.sqrt(r1)
    curved = (s > 0) & (r2 > 0)
    s_safe = jnp.where(curved, s, 1.0)
    alpha = jnp.where(curved, 1.0 - jnp.sqrt(jnp.maximum(1.0 + 2.0 * s_safe * r2 / r1, 0.0)),
                      0.0)
    r_c = (sqrt_r1 / (1.0 - alpha)) * r
    A = sqrt_r1 * (jnp.eye(r.shape[0], dtype=r.dtype) - (alpha / s_safe) * jnp.outer(r, r))
    return r_c, A


def robust_residual(loss: str, a, r, robust=None):
    """e = sqrt(rho(|r|^2) / |r|^2) r, so |e|^2 = rho(|r|^2); robust = 0 (a scalar flag):
    e = r, the observation outside the loss."""
    if loss == "trivial":
        return r
    ratio = rho_over_s(loss, jnp.sum(r * r), a)
    if robust is not None:
        ratio = jnp.where(robust > 0, ratio, 1.0)
    return jnp.sqrt(ratio) * r


def left_jacobian(omega):
    """Left Jacobian of SO(3) (3, 3): exp(omega + d) ~= exp(J_l d) exp(omega)."""
    th2 = jnp.sum(omega * omega)
    small = th2 < 1e-10
    th2_safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(th2_safe)
    b = jnp.where(small, 0.5 - th2 / 24, (1 - jnp.cos(th)) / th2_safe)
    c = jnp.where(small, 1.0 / 6 - th2 / 120, (th - jnp.sin(th)) / (th2_safe * th))
    K = so3.hat(omega)
    return jnp.eye(3, dtype=omega.dtype) + b * K + c * (K @ K)


def reprojection_residual(model, loss, loss_scale, theta, R, t, X, pixel, weight, robust=None):
    """Robustified, weighted reprojection residual e (2,) of one observation. An observation
    whose point is invalid for the model (behind the camera, outside its domain) contributes
    zero, as in Ceres/COLMAP; the solver counts such observations in `num_invalid`.
    robust: None (the loss applies) or this observation's flag (0: outside the loss)."""
    uv, valid = model.project(theta, R @ X + t)
    weight = jnp.where(valid, weight, 0.0)
    return robust_residual(loss, loss_scale, (uv - pixel) * weight, robust)


def _mat_vec(A, x):
    """A @ x for a small matrix, written elementwise (tiny batched dots are slow on XLA:CPU)."""
    return jnp.sum(A * x[None, :], axis=1)


def _mat_mat(A, B):
    """A @ B for small matrices, elementwise broadcast-and-sum."""
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def _value_and_jac(f, a, b):
    """f(a, b) and its Jacobians by one JVP per input coordinate, unrolled: under vmap this is
    straight-line elementwise code, faster on XLA:CPU than jax.jacfwd's nested vmap."""
    za, zb = jnp.zeros_like(a), jnp.zeros_like(b)
    val = f(a, b)
    cols_a = [jax.jvp(f, (a, b), (za.at[k].set(1.0), zb))[1] for k in range(a.shape[0])]
    cols_b = [jax.jvp(f, (a, b), (za, zb.at[k].set(1.0)))[1] for k in range(b.shape[0])]
    return val, jnp.stack(cols_a, -1), jnp.stack(cols_b, -1)


def reprojection_jacobian(model, loss, loss_scale, intr_cols, theta, R, Jl, t, X, pixel, weight,
                          robust=None):
    """Linear-model residual (2,) and its blocks: camera side (2, 6 + k) ordered (omega, t,
    intrinsics `intr_cols`), point (2, 3). Chain rule through the model's jacfwd at the camera
    point. Trivial loss: r and its Jacobian; robust: Ceres's corrected r_c and J_c (robust = 0:
    r and J)."""
    RX = _mat_vec(R, X)
    pc = RX + t

    def proj(th, p):
        return model.project(th, p)[0]

    uv, J_th, J_pc = _value_and_jac(proj, theta, pc)
    weight = jnp.where(model.project(theta, pc)[1], weight, 0.0)  # invalid -> no contribution
    r = (uv - pixel) * weight
    if loss == "trivial":
        e = r
        J_pc = weight * J_pc
        J_th = weight * J_th
    else:
        e, A = corrector(loss, loss_scale, r, robust)  # model residual r_c, J_c = A J
        A = weight * A
        J_pc = _mat_mat(A, J_pc)
        J_th = _mat_mat(A, J_th)
    J_th = J_th[:, jnp.asarray(intr_cols, dtype=int)] if len(intr_cols) else J_th[:, :0]
    # row_j(J_pc) (-[RX]_x) = (RX x row_j)^T, then the left Jacobian of the increment
    J_w = _mat_mat(jnp.cross(RX[None, :], J_pc), Jl)
    J_cam = jnp.concatenate([J_w, J_pc, J_th], axis=1)
    J_pt = _mat_mat(J_pc, R)
    return e, J_cam, J_pt


def camera_center_residual(R, t, prior_xyz, prior_weight):
    """(C - prior) * weight with C = -R^T t (3,)."""
    return (-(R.T @ t) - prior_xyz) * prior_weight
