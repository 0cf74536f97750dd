"""ba.solve on tiny synthetic blocks with known truth, against dense references.

Compiles are the expensive part: each module fixture solves one configuration once and
several tests read it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from jax.flatten_util import ravel_pytree

import jaxcal.ba as ba
from jaxcal.ba import linear, lm, normal
from jaxcal.ba.adjustment import problem_data
from jaxcal.ba.data import initial_unknowns
from jaxcal.ba.plan import analyze, free_intrinsic_columns
from jaxcal.ba.result import project_all
from jaxcal.geometry import so3 as jaxcal_so3

from tests.ba.synth import make_block

NAMES = ("f", "cx", "cy", "k1", "k2")


@pytest.fixture(scope="module")
def block():
    # the golden gcp block (tests/reference/make_ba_golden.py): lm_result's solve and
    # covariance share test_golden.py's gcp_lm_cholesky compile
    return make_block(seed=1, n_img=8, n_pt=60, noise_px=0.5, n_gcp=6, n_check=4)


@pytest.fixture(scope="module")
def lm_result(block):
    truth, start = block
    return ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.controlled(),
                    options=ba.SolveOptions(), throw=True)


_DENSE = {}


class Dense:
    """A problem's plan and data, its unknowns flattened (ravel_pytree order: rot, trans,
    intr, pts), the free mask over them (the solve's masks), and the dense residual function
    of the flat unknowns with its jacfwd Jacobian (compiled once per structure)."""

    def __init__(self, problem, refine, gauge, options):
        self.plan = plan = analyze(problem, refine, gauge, options)
        self.st = st = plan.structure
        self.data = data = problem_data(plan, problem)
        self.y0 = initial_unknowns(st, data)
        self.x0, self.unravel = ravel_pytree(self.y0)
        pm = np.asarray(plan.pose_mask)
        self.free = np.concatenate([pm[:, :3].ravel(), pm[:, 3:].ravel(),
                                    np.asarray(plan.intr_mask).ravel(),
                                    np.repeat(plan.point_mask, 3)]) > 0
        n = 6 * st.n_img
        self.intr_slice = slice(n, n + st.k * st.n_cam)
        self.pts_start = n + st.k * st.n_cam
        key = (st, jax.tree_util.tree_structure(data))
        if key not in _DENSE:
            unravel = self.unravel

            def r(x, d):
                return ravel_pytree(normal.residual_fn(st, unravel(x), d))[0]
            _DENSE[key] = (jax.jit(r), jax.jit(jax.jacfwd(r)))
        self._r, self._J = _DENSE[key]

    def r(self, x):
        return self._r(x, self.data)

    def J(self, x):
        return self._J(x, self.data)


def test_solve_converges_and_reports_contract_fields(lm_result):
    s = lm_result.summary
    assert s.termination == "converged" and s.success
    assert s.final_cost < 1e-2 * s.initial_cost
    rep = lm_result.report()
    for key in ("initial_cost", "final_cost", "rms_px", "iterations", "termination",
                "compile_time_s", "solve_time_s", "num_cameras", "num_points",
                "num_observations", "sigma0", "num_outliers_rejected", "per_image",
                "intrinsics", "check_points"):
        assert key in rep
    # the reported cost is the Ceres cost 0.5 * sum((reprojection / sigma)^2) + GCP terms
    p = lm_result.problem
    uv, _ = project_all(p)
    e = (uv - p.obs_pixels) / p.obs_sigma_px[:, None]
    X = p.points[p.gcp_point]
    g = (X - p.gcp_xyz) / p.gcp_sigma
    assert np.isclose(s.final_cost, 0.5 * np.sum(e * e) + 0.5 * np.sum(g * g), rtol=1e-10)
    assert np.isclose(s.rms_px, np.sqrt(np.mean(np.sum((uv - p.obs_pixels) ** 2, 1))), rtol=1e-10)
    assert np.all(lm_result.per_image["num_obs"] == 60)


def test_intrinsics_recovered_within_three_posterior_sigma(block, lm_result):
    truth, _ = block
    (grp,) = lm_result.intrinsics_report
    assert grp["names"] == list(NAMES)
    err = np.asarray(grp["values"]) - truth.intrinsics[0]
    assert np.all(np.abs(err) < 3 * np.asarray(grp["sigma"])), (err, grp["sigma"])
    # noise was simulated with the sigma given to the solver: sigma0 near 1
    assert 0.85 < lm_result.summary.sigma0 < 1.15


def test_lm_reaches_the_dense_scipy_minimum(block, lm_result):
    truth, start = block
    d = Dense(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    assert d.free.all()
    ref = scipy.optimize.least_squares(lambda x: np.asarray(d.r(x)), np.asarray(d.x0),
                                       jac=lambda x: np.asarray(d.J(x)), method="lm",
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.isclose(lm_result.summary.final_cost, ref.cost, rtol=1e-7)
    yref = d.unravel(jnp.asarray(ref.x))
    cols = list(d.st.intr_cols)
    # same minimum up to the ftol stop: within 2 % of a posterior sigma
    sig = np.asarray(lm_result.intrinsics_report[0]["sigma"])
    diff = lm_result.problem.intrinsics[0][cols] - np.asarray(yref.intr[0])
    assert np.all(np.abs(diff) < 0.02 * sig), diff / sig


def test_posterior_covariance_equals_dense_inverse(block, lm_result):
    truth, start = block
    d = Dense(lm_result.problem, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    Jd = np.asarray(d.J(d.x0))
    res = np.asarray(d.r(d.x0))
    dof = Jd.shape[0] - Jd.shape[1]
    sigma0_sq = np.sum(res * res) / dof
    C = sigma0_sq * np.linalg.inv(Jd.T @ Jd)
    C_intr = C[d.intr_slice, d.intr_slice]
    grp = lm_result.intrinsics_report[0]
    sig = np.sqrt(np.diag(C_intr))
    np.testing.assert_allclose(grp["sigma"], sig, rtol=1e-6)
    np.testing.assert_allclose(grp["correlation"], C_intr / np.outer(sig, sig), atol=1e-6)
    np.testing.assert_allclose(lm_result.summary.sigma0, np.sqrt(sigma0_sq), rtol=1e-8)
    # one point's covariance through the Schur complement
    p0 = d.pts_start
    Cp = C[p0:p0 + 3, p0:p0 + 3]
    np.testing.assert_allclose(lm_result.point_covariance([0])[0], Cp, rtol=1e-5)


def test_check_points_are_triangulated_with_small_residuals(block, lm_result):
    cp = lm_result.check_points
    assert cp is not None and np.all(cp["valid"])
    # check points were observed with 0.5 px noise from 10 m: centimetre level
    assert cp["rmse_3d"] < 0.05
    np.testing.assert_allclose(np.sqrt(np.mean(cp["residuals"] ** 2, 0)),
                               [cp["rmse_x"], cp["rmse_y"], cp["rmse_z"]], rtol=1e-12)


def test_gauss_newton_reaches_the_same_minimum_as_lm(block, lm_result):
    truth, start = block
    gn = ba.solve(start, refine=ba.Refine(), gauge=ba.Gauge.controlled(),
                  options=ba.SolveOptions(method="gn", covariance=False), throw=True)
    assert np.isclose(gn.summary.final_cost, lm_result.summary.final_cost, rtol=1e-7)
    sig = np.asarray(lm_result.intrinsics_report[0]["sigma"])
    assert np.all(np.abs(gn.problem.intrinsics[0] - lm_result.problem.intrinsics[0]) < 0.02 * sig)


_TRIAL = {}


def _damped_trial(start, opts, lam):
    """One damped Schur step from the start (gauge first_pose_and_scale), its two predicted
    reductions, and the dense references: (dense, step, pred_blocks, pred_damped, r0, J0)."""
    dn = Dense(start, ba.Refine(), ba.Gauge.first_pose_and_scale(), opts)
    st = dn.st
    solver = lm.make_linear_solver(st, opts)
    key = (st, solver)
    if key not in _TRIAL:  # compiled once per structure and linear solver (the tests share it)
        @jax.jit
        def trial(y0, data, lam):
            b = normal.normal_blocks(st, y0, data, data.pose_mask)
            d = normal.split_step(st, *linear.schur_step(st, b, data, lam, solver))
            return (ravel_pytree(d)[0], normal.model_reduction(st, b, data, d),
                    normal.damped_model_reduction(st, b, d, lam))
        _TRIAL[key] = trial

    step, p_blocks, p_damped = (np.asarray(a) for a in _TRIAL[key](dn.y0, dn.data, lam))
    return dn, step, p_blocks, p_damped, np.asarray(dn.r(dn.x0)), np.asarray(dn.J(dn.x0))


@pytest.mark.parametrize("linear_solver", ["dense_cholesky", "pcg"])
def test_schur_step_equals_dense_normal_equation_step(block, linear_solver):
    truth, start = block
    lam = 1e-3
    opts = ba.SolveOptions(linear_solver=linear_solver, pcg_eta=1e-14, pcg_max_iterations=400)
    dn, step, _, _, res, Jd = _damped_trial(start, opts, lam)
    # held gauge columns (first pose, one translation of the scale image) are zero
    mask = dn.free
    assert (~mask).sum() == 7
    Jf = Jd[:, mask]
    H = Jf.T @ Jf
    D = np.clip(np.diag(H), 1e-6, 1e32)
    ref = -np.linalg.solve(H + lam * np.diag(D), Jf.T @ res)
    assert np.all(step[~mask] == 0)
    np.testing.assert_allclose(step[mask], ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    assert np.linalg.norm(step[mask] - ref) <= 1e-9 * np.linalg.norm(ref)


def test_predicted_reduction_equals_the_dense_linear_model(block):
    """The trust region's predicted cost change from the blocks (`model_reduction`) and from
    the exact damped solve (`damped_model_reduction`, the Cholesky paths) both equal
    0.5 (|r + J d|^2 - |r|^2) with the dense Jacobian."""
    truth, start = block
    _, step, p_blocks, p_damped, res, Jd = _damped_trial(
        start, ba.SolveOptions(linear_solver="dense_cholesky"), 1e-3)
    ref = 0.5 * (np.sum((res + Jd @ step) ** 2) - np.sum(res ** 2))
    assert ref < 0
    np.testing.assert_allclose(p_blocks, ref, rtol=1e-9)
    np.testing.assert_allclose(p_damped, ref, rtol=1e-9)


def test_fixed_parameters_come_back_bitwise_unchanged(block):
    truth, start = block
    refine = ba.Refine(intrinsics=("f", "k1"), fixed_images=(2,), fixed_points=(0, 7))
    # lm_result's options: its compiled solve (and covariance) serve this fix pattern too
    res = ba.solve(start, refine=refine, gauge=ba.Gauge.controlled(),
                   options=ba.SolveOptions(), throw=True)
    p = res.problem
    assert p.intrinsics[0, 1].tobytes() == start.intrinsics[0, 1].tobytes()  # cx
    assert p.intrinsics[0, 2].tobytes() == start.intrinsics[0, 2].tobytes()  # cy
    assert p.intrinsics[0, 4].tobytes() == start.intrinsics[0, 4].tobytes()  # k2
    assert p.quat_wxyz[2].tobytes() == start.quat_wxyz[2].tobytes()
    assert p.translation[2].tobytes() == start.translation[2].tobytes()
    assert p.points[[0, 7]].tobytes() == start.points[[0, 7]].tobytes()
    assert p.intrinsics[0, 0] != start.intrinsics[0, 0] and p.intrinsics[0, 3] != 0.0
    assert not np.array_equal(p.quat_wxyz[3], start.quat_wxyz[3])


def test_cauchy_loss_absorbs_ten_percent_gross_outliers(block, lm_result):
    truth, start = block
    rng = np.random.default_rng(5)
    n = start.num_observations
    bad = rng.choice(n, n // 10, replace=False)
    px = start.obs_pixels.copy()
    px[bad] += rng.choice([-1, 1], (len(bad), 2)) * rng.uniform(15, 40, (len(bad), 2))
    noisy = start.replace(obs_pixels=px)
    opts = ba.SolveOptions(loss="cauchy", loss_scale_px=2.0, covariance=False)
    cau = ba.solve(noisy, refine=ba.Refine(), gauge=ba.Gauge.controlled(), options=opts)
    plain = ba.solve(noisy, refine=ba.Refine(), gauge=ba.Gauge.controlled(),
                     options=ba.SolveOptions(), throw=False)  # same compile as lm_result
    sig = np.asarray(lm_result.intrinsics_report[0]["sigma"])
    err_c = np.abs(cau.problem.intrinsics[0] - truth.intrinsics[0]) / sig
    err_p = np.abs(plain.problem.intrinsics[0] - truth.intrinsics[0]) / sig
    assert np.all(err_c < 4), err_c
    assert err_p.max() > 2 * err_c.max()
    # the robust cost is Ceres's: 0.5 * sum a^2 log(1 + s / a^2)
    uv, _ = project_all(cau.problem)
    s = np.sum(((uv - px) / noisy.obs_sigma_px[:, None]) ** 2, 1)
    X = cau.problem.points[noisy.gcp_point]
    g = (X - noisy.gcp_xyz) / noisy.gcp_sigma
    want = 0.5 * np.sum(4.0 * np.log1p(s / 4.0)) + 0.5 * np.sum(g * g)
    assert np.isclose(cau.summary.final_cost, want, rtol=1e-10)


def test_outlier_rejection_drops_the_injected_gross_errors(block):
    truth, start = block
    rng = np.random.default_rng(7)
    bad = rng.choice(start.num_observations, 12, replace=False)
    px = start.obs_pixels.copy()
    px[bad] += 30.0
    noisy = start.replace(obs_pixels=px)
    opts = ba.SolveOptions(loss="cauchy", loss_scale_px=2.0, covariance=False,
                           outlier_sigma=5.0, outlier_rounds=2)
    res = ba.solve(noisy, refine=ba.Refine(), gauge=ba.Gauge.controlled(), options=opts)
    assert res.summary.num_outliers_rejected >= 12
    assert res.summary.num_outliers_rejected < 20
    assert np.sum(res.per_image["num_obs"]) == start.num_observations - \
        res.summary.num_outliers_rejected


def test_undefined_datum_raises_a_clear_error(block):
    truth, start = block
    free = start.replace(gcp_point=None, gcp_xyz=None, gcp_sigma=None)
    with pytest.raises(ValueError, match="datum is undefined.*7 of 7.*scale"):
        ba.solve(free, refine=ba.Refine(), gauge=ba.Gauge.controlled())
    two = start.replace(gcp_point=start.gcp_point[:2], gcp_xyz=start.gcp_xyz[:2],
                        gcp_sigma=start.gcp_sigma[:2])
    with pytest.raises(ValueError, match="rotation"):
        ba.solve(two, refine=ba.Refine(), gauge=ba.Gauge.controlled())
    with pytest.raises(ValueError, match="gauge=...") :
        ba.solve(start)
    with pytest.raises(ValueError, match="Gauss-Newton"):
        ba.solve(start, gauge=ba.Gauge.free(), options=ba.SolveOptions(method="gn"))


def test_rank_deficient_problems_are_refused_with_a_clear_error(block):
    truth, start = block
    keep = start.obs_image != 3
    unseen = start.replace(obs_pixels=start.obs_pixels[keep], obs_image=start.obs_image[keep],
                           obs_point=start.obs_point[keep], obs_sigma_px=start.obs_sigma_px[keep])
    with pytest.raises(ValueError, match="image 3 has no observations.*fixed_images"):
        ba.solve(unseen, refine=ba.Refine(), gauge=ba.Gauge.controlled())
    with pytest.raises(ValueError, match="method='dogleg'.*one of"):
        ba.solve(start, gauge=ba.Gauge.controlled(), options=ba.SolveOptions(method="dogleg"))
    with pytest.raises(ValueError, match="no parameter 'k9'"):
        ba.solve(start, refine=ba.Refine(intrinsics=("f", "k9")), gauge=ba.Gauge.controlled())


def test_robust_losses_follow_the_ceres_definitions():
    from jaxcal.ba.residuals import rho
    s = jnp.array([0.0, 0.25, 1.0, 4.0, 100.0])
    a = 2.0
    np.testing.assert_allclose(rho("trivial", s, a), s)
    np.testing.assert_allclose(rho("huber", s, a), np.where(s <= 4, s, 2 * a * np.sqrt(s) - 4))
    np.testing.assert_allclose(rho("cauchy", s, a), 4 * np.log1p(s / 4), rtol=1e-12)
    np.testing.assert_allclose(rho("soft_l1", s, a), 8 * (np.sqrt(1 + s / 4) - 1), rtol=1e-12)


def test_observations_behind_the_camera_contribute_nothing(block):
    """As in Ceres/COLMAP: an observation whose point is behind its camera has zero residual
    (not the finite placeholder projection), every other observation is untouched."""
    truth, start = block
    R0 = np.asarray(jaxcal_so3.matrix_from_quat(start.quat_wxyz[0]))
    center0 = -R0.T @ start.translation[0]
    pts = start.points.copy()
    pts[0] = center0 - 2.0 * R0[2]  # 2 m behind image 0, along its optical axis
    moved = start.replace(points=pts)
    dm = Dense(moved, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    e = np.asarray(normal.residual_fn(dm.st, dm.y0, dm.data)[0])
    behind = (moved.obs_point == 0) & (moved.obs_image == 0)
    assert behind.sum() == 1
    assert np.all(e[behind] == 0.0)
    ds = Dense(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    e_start = np.asarray(normal.residual_fn(ds.st, ds.y0, ds.data)[0])
    others = moved.obs_point != 0
    np.testing.assert_array_equal(e[others], e_start[others])
    assert np.all(np.abs(e[(moved.obs_point == 0) & ~behind]) > 0)


def test_metadata_parameters_are_never_refined():
    from jaxcal.camera import get_model

    model = get_model("METASHAPE_FRAME")
    cols = free_intrinsic_columns("METASHAPE_FRAME", ba.Refine())
    assert {model.param_names[c] for c in cols}.isdisjoint(model.metadata_names)
    assert len(cols) == model.num_params - len(model.metadata_names)
    with pytest.raises(ValueError, match="metadata"):
        free_intrinsic_columns("METASHAPE_FRAME", ba.Refine(intrinsics=("f", "width")))
