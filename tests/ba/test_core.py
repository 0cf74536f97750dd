"""make_core: the pure, vmap-able solve core (Monte Carlo)."""

import jax
import numpy as np
import pytest

import jaxcal.ba as ba
from tests.ba.synth import make_block

NOISE = 0.5


@pytest.fixture(scope="module")
def setup():
    # same structure and options as test_solve's lm_result, so the plain solve shares a compile
    truth, start = make_block(seed=1, n_img=8, n_pt=100, noise_px=NOISE, n_gcp=6, n_check=4)
    exact, _ = make_block(seed=1, n_img=8, n_pt=100, noise_px=0.0, n_gcp=6, n_check=4,
                          perturb=False)
    core = ba.make_core(start, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    return truth, start, exact, core


def _trials(start, exact, core, n, seed):
    rng = np.random.default_rng(seed)
    px = exact.obs_pixels[None] + NOISE * rng.standard_normal((n,) + exact.obs_pixels.shape)
    batched, axes = core.batch([start.replace(obs_pixels=p) for p in px])
    # only the pixels differ between trials: everything else stays unbatched
    assert sum(a == 0 for a in jax.tree_util.tree_leaves(axes)) == 1
    return batched, axes, px


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_vmapped_core_matches_one_solve_per_trial(setup):
    truth, start, exact, core = setup
    batched, axes, px = _trials(start, exact, core, 3, seed=11)
    out = jax.vmap(core, in_axes=(axes,))(batched)
    assert out["final_cost"].shape == (3,)
    assert np.all(np.asarray(out["successful"]))
    for i in range(3):
        single = ba.solve(start.replace(obs_pixels=px[i]), refine=ba.Refine(),
                          gauge=ba.Gauge.controlled(), options=ba.SolveOptions())
        assert np.isclose(float(out["final_cost"][i]), single.summary.final_cost, rtol=1e-9)
        np.testing.assert_allclose(out["intrinsics"][i], single.problem.intrinsics, rtol=1e-8)
        sig = np.sqrt(np.diag(np.asarray(out["intrinsics_cov"][i])))
        np.testing.assert_allclose(sig, single.intrinsics_report[0]["sigma"], rtol=1e-6)


@pytest.mark.slow
def test_monte_carlo_scatter_matches_posterior_covariance(setup):
    truth, start, exact, core = setup
    n = 64
    batched, axes, _ = _trials(start, exact, core, n, seed=3)
    out = jax.vmap(core, in_axes=(axes,))(batched)
    assert np.all(np.asarray(out["successful"]))
    est = np.asarray(out["intrinsics"])[:, 0, :]
    emp_sd = est.std(axis=0, ddof=1)
    post_sd = np.sqrt(np.einsum("nii->ni", np.asarray(out["intrinsics_cov"]))).mean(0)
    ratio = emp_sd / post_sd
    # 64 draws: the sample sd is within ~ +-25 % of the truth at 2.8 sigma
    assert np.all((ratio > 0.7) & (ratio < 1.35)), ratio
    # unbiased: mean error within 3 standard errors
    bias = est.mean(0) - truth.intrinsics[0]
    assert np.all(np.abs(bias) < 3 * post_sd / np.sqrt(n)), bias / (post_sd / np.sqrt(n))
    # sigma0 estimates the simulated noise
    assert abs(float(np.mean(out["sigma0"])) - 1.0) < 0.05
