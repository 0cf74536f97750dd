"""Robust losses: jaxcal's minimum against scipy.optimize.least_squares (its own Triggs-style
robust scaling) on the same cost, and the Cauchy COLMAP cross-check against Ceres.

scipy applies `loss` to each scalar residual; Ceres (and jaxcal) to each 2-vector block. The
reference therefore uses a callable loss that sums the two squared components of an
observation: cost 0.5 rho(s) per observation, gradient factor rho'(s), curvature rho''(s).
"""

from __future__ import annotations

import sys

import jax
import numpy as np
import pytest
import scipy.optimize

import jaxcal.ba as ba
from jaxcal.ba import normal
from jaxcal.ba.result import project_all

from tests.ba.synth import make_block

SCALE_PX = 2.0


def _rho_np(loss, s, a):
    """(rho, rho', rho'') of the Ceres losses, written independently in numpy."""
    a2 = a * a
    if loss == "cauchy":
        return a2 * np.log1p(s / a2), 1 / (1 + s / a2), -1 / (a2 * (1 + s / a2) ** 2)
    if loss == "soft_l1":
        q = np.sqrt(1 + s / a2)
        return 2 * a2 * (q - 1), 1 / q, -0.5 / (a2 * q ** 3)
    if loss == "huber":
        big = s > a2
        ss = np.maximum(s, a2)
        return (np.where(big, 2 * a * np.sqrt(ss) - a2, s), np.where(big, a / np.sqrt(ss), 1.0),
                np.where(big, -0.5 * a / ss ** 1.5, 0.0))
    raise ValueError(loss)


def make_outlier_block(seed=12):
    """6 images, 50 points, 0.5 px noise, 12% of the observations off by 10-40 px (with the
    exact Jacobian of sqrt(rho/s) r as the model, Cauchy ran points off to 1e12 px here)."""
    truth, start = make_block(seed=3, n_img=6, n_pt=50, noise_px=0.5)
    rng = np.random.default_rng(seed)
    n = start.num_observations
    bad = rng.choice(n, int(0.12 * n), replace=False)
    px = start.obs_pixels.copy()
    px[bad] += rng.choice([-1, 1], (len(bad), 2)) * rng.uniform(10, 40, (len(bad), 2))
    return start.replace(obs_pixels=px)


@pytest.fixture(scope="module")
def outlier_block():
    return make_outlier_block()


@pytest.fixture(scope="module")
def plain_residual(outlier_block):
    return make_plain_residual(outlier_block)


def make_plain_residual(outlier_block):
    """Flat start x0 and the plain weighted reprojection residual r(x) (N*2,) of the solve's
    own unknowns (rotation increments, translations, free intrinsics, points)."""
    from tests.ba.test_solve import Dense

    d = Dense(outlier_block, ba.Refine(), ba.Gauge.first_pose_and_scale(), ba.SolveOptions())
    st, data, unravel, mask = d.st, d.data, d.unravel, d.free
    x0 = np.asarray(d.x0)

    def full(xf):
        return jax.numpy.asarray(x0).at[np.flatnonzero(mask)].set(xf)

    def plain(xf):
        return normal.residual_fn(st, unravel(full(xf)), data)[0].reshape(-1)

    r = jax.jit(plain)
    J = jax.jit(jax.jacfwd(plain))
    return x0[mask], (lambda x: np.asarray(r(x))), (lambda x: np.asarray(J(x)))


def _scipy_cost(plain_residual, loss, a):
    x0, r, J = plain_residual

    def block_loss(z):
        s = z.reshape(-1, 2).sum(1)
        rho, r1, r2 = _rho_np(loss, s, a)
        return np.stack([np.repeat(0.5 * rho, 2), np.repeat(r1, 2), np.repeat(r2, 2)])

    sol = scipy.optimize.least_squares(r, x0, jac=J, loss=block_loss, method="trf",
                                       x_scale="jac", ftol=1e-12, xtol=1e-12, gtol=1e-12,
                                       max_nfev=300)
    s = np.sum(r(sol.x).reshape(-1, 2) ** 2, 1)
    return 0.5 * np.sum(_rho_np(loss, s, a)[0]), sol


# CI time: huber and soft_l1 (6-7 s each; a compile per loss) run with -m slow, cauchy in CI;
# every loss's gradient is checked in CI below
@pytest.mark.parametrize("loss", ["cauchy", pytest.param("huber", marks=pytest.mark.slow),
                                  pytest.param("soft_l1", marks=pytest.mark.slow)])
def test_robust_solution_is_no_worse_than_scipy_least_squares(outlier_block, plain_residual,
                                                               loss):
    want, sol = _scipy_cost(plain_residual, loss, SCALE_PX)
    res = ba.solve(outlier_block, refine=ba.Refine(), gauge=ba.Gauge.first_pose_and_scale(),
                   options=ba.SolveOptions(loss=loss, loss_scale_px=SCALE_PX, covariance=False,
                                           max_steps=300, ftol=1e-12), throw=False)
    uv, _ = project_all(res.problem)
    p = outlier_block
    s = np.sum(((uv - p.obs_pixels) / p.obs_sigma_px[:, None]) ** 2, 1)
    got = 0.5 * np.sum(_rho_np(loss, s, SCALE_PX)[0])
    assert np.isclose(res.summary.final_cost, got, rtol=1e-10)
    assert sol.status > 0, sol.message
    assert got <= want * (1 + 1e-9), (got, want)


@pytest.mark.parametrize("loss", ["cauchy", "huber", "soft_l1"])
def test_corrected_model_has_the_exact_robust_gradient(loss):
    """Ceres's corrector: J_c^T r_c is the gradient of 0.5 rho(|r|^2) (autodiff reference),
    and rho', rho'' agree with autodiff of rho, in and beyond the loss scale."""
    from jaxcal.ba.residuals import corrector, rho, rho_derivatives

    rng = np.random.default_rng(0)
    a = 2.0
    for scale in (0.5, 3.0, 30.0):
        r = rng.normal(size=2) * scale
        J = rng.normal(size=(2, 5))
        r_c, A = corrector(loss, a, jax.numpy.asarray(r))
        got = np.asarray((A @ J).T @ r_c)
        want = jax.grad(lambda x: 0.5 * rho(loss, jax.numpy.sum((r + J @ x) ** 2), a))(
            jax.numpy.zeros(5))
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-14)
        s = float(r @ r)
        d1, d2 = rho_derivatives(loss, jax.numpy.asarray(s), a)
        np.testing.assert_allclose(d1, jax.grad(lambda z: rho(loss, z, a))(s), rtol=1e-10)
        np.testing.assert_allclose(d2, jax.grad(jax.grad(lambda z: rho(loss, z, a)))(s),
                                   rtol=1e-10, atol=1e-15)


@pytest.mark.slow
def test_cauchy_colmap_crosscheck_reaches_the_ceres_cost(tmp_path):
    """The COLMAP engineer's reproduction: example 05's model, Cauchy loss at 0.5 px; jaxcal's
    final cost equals Ceres's (pycolmap.bundle_adjustment) to 1e-6 relative (it was 48.36 vs
    42.86 while invalid observations still carried a placeholder residual)."""
    import subprocess
    from pathlib import Path

    pytest.importorskip("pycolmap")
    from jaxcal.validate.colmap import crosscheck

    root = Path(__file__).parents[2]
    subprocess.run([sys.executable, str(root / "examples" / "05_colmap_crosscheck.py"), "--quick",
                    "--out", str(tmp_path / "e5")], check=True, capture_output=True, timeout=600)
    rep = crosscheck(tmp_path / "e5" / "input", tmp_path / "cc", loss="cauchy", loss_scale=0.5,
                     covariance=False, progress=lambda m: None)
    q = next(q for q in rep["quantities"] if q["name"].startswith("final cost"))
    assert abs(q["jaxcal"] - q["colmap"]) <= 1e-6 * q["colmap"], q
