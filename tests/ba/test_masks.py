"""Free/fixed is data: one compiled solver serves every fix pattern of a problem structure,
and held parameters come back bitwise unchanged; a zero-information intrinsic prior is no
prior."""

import pytest
import numpy as np

import jaxcal.ba as ba
from jaxcal.ba.adjustment import num_compiled
from tests.ba.synth import make_block


def test_one_compile_serves_every_fix_pattern():
    _, start = make_block(seed=5, n_img=6, n_pt=50, noise_px=0.5, n_gcp=5)
    opts = ba.SolveOptions(covariance=False)
    patterns = [ba.Refine(), ba.Refine(intrinsics=()), ba.Refine(intrinsics=("f", "k1")),
                ba.Refine(fixed_images=(1, 4)), ba.Refine(points=False),
                ba.Refine(fixed_points=tuple(range(10)), intrinsics=("cx", "cy"))]
    results = []
    before = None
    for k, refine in enumerate(patterns):
        results.append(ba.solve(start, refine=refine, gauge=ba.Gauge.controlled(), options=opts,
                                throw=False))
        if k == 0:
            before = num_compiled()
    assert num_compiled() == before  # no recompile after the first pattern
    assert all(r.summary.termination == "converged" for r in results)
    p = results[1].problem  # intrinsics held
    assert p.intrinsics.tobytes() == start.intrinsics.tobytes()
    p = results[3].problem
    assert p.quat_wxyz[[1, 4]].tobytes() == start.quat_wxyz[[1, 4]].tobytes()
    assert p.translation[[1, 4]].tobytes() == start.translation[[1, 4]].tobytes()
    assert results[4].problem.points.tobytes() == start.points.tobytes()
    p = results[5].problem
    assert p.points[:10].tobytes() == start.points[:10].tobytes()
    held = [0, 3, 4]  # f, k1, k2 of RADIAL held, cx, cy free
    assert p.intrinsics[0, held].tobytes() == start.intrinsics[0, held].tobytes()
    assert not np.array_equal(p.intrinsics[0, 1:3], start.intrinsics[0, 1:3])
    # fewer free parameters cannot fit better than all free (same data, same minimum class)
    assert results[0].summary.final_cost <= min(r.summary.final_cost for r in results[1:]) + 1e-9


@pytest.mark.slow  # CI time: > 13 s on 2 cores (run with -m slow)
def test_zero_information_intrinsic_prior_is_no_prior():
    _, start = make_block(seed=6, n_img=6, n_pt=50, noise_px=0.5, n_gcp=5)
    opts = ba.SolveOptions(covariance=True)
    plain = ba.solve(start, gauge=ba.Gauge.controlled(), options=opts)
    P = start.num_cameras, start.intrinsics.shape[1]
    flat = start.replace(intrinsic_prior_mean=np.zeros(P),
                         intrinsic_prior_cov=np.diag(np.full(P[1], np.inf))[None])
    withp = ba.solve(flat, gauge=ba.Gauge.controlled(), options=opts)
    assert np.isclose(withp.summary.final_cost, plain.summary.final_cost, rtol=1e-12)
    np.testing.assert_allclose(withp.problem.intrinsics, plain.problem.intrinsics, rtol=1e-12)
    assert np.isclose(withp.summary.sigma0, plain.summary.sigma0, rtol=1e-12)


@pytest.mark.slow  # 16 s on 2 cores: CI time
def test_infinite_sigma_observations_are_left_out_exactly():
    """A held-out view (sigma inf, pose held) gives the solution of the problem without its
    observations, and its pose comes back bitwise."""
    _, start = make_block(seed=5, n_img=6, n_pt=50, noise_px=0.5, n_gcp=5)
    opts = ba.SolveOptions(covariance=True)
    sig = start.obs_sigma_px.copy()
    sig[start.obs_image == 2] = np.inf
    held = ba.solve(start.replace(obs_sigma_px=sig), refine=ba.Refine(fixed_images=(2,)),
                    gauge=ba.Gauge.controlled(), options=opts)
    keep = start.obs_image != 2
    # without image 2's observations every point is still seen by 5 images
    cut = start.replace(obs_pixels=start.obs_pixels[keep], obs_image=start.obs_image[keep],
                        obs_point=start.obs_point[keep], obs_sigma_px=start.obs_sigma_px[keep])
    ref = ba.solve(cut, refine=ba.Refine(fixed_images=(2,)), gauge=ba.Gauge.controlled(),
                   options=opts)
    assert np.isclose(held.summary.final_cost, ref.summary.final_cost, rtol=1e-10)
    np.testing.assert_allclose(held.problem.intrinsics, ref.problem.intrinsics, rtol=1e-9)
    np.testing.assert_allclose(held.summary.rms_px, ref.summary.rms_px, rtol=1e-9)
    np.testing.assert_allclose(held.summary.sigma0, ref.summary.sigma0, rtol=1e-9)
    assert held.problem.quat_wxyz[2].tobytes() == start.quat_wxyz[2].tobytes()
    assert held.per_image["num_obs"][2] == 0
