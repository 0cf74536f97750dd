"""Problem -> analyze -> solve: a plan is reused by `solve(plan=...)` with the same result as
a fresh analysis, refused for a problem of another structure, and the execution strategies
(`SolveOptions.execution`) reach the same solution, recorded in the summary."""

from __future__ import annotations

import numpy as np
import pytest

import jaxcal.ba as ba
from tests.ba.synth import make_block

REFINE = ba.Refine(intrinsics="all")
GAUGE = ba.Gauge.first_pose_and_scale()
OPTS = ba.SolveOptions(ftol=1e-12, covariance=False)


@pytest.fixture(scope="module")
def block():
    _, start = make_block(seed=5, n_img=6, n_pt=50)
    return start


def _params(res):
    p = res.problem
    return [np.asarray(a) for a in (p.intrinsics, p.quat_wxyz, p.translation, p.points)]


def test_a_plan_is_reused_with_the_result_of_a_fresh_analysis(block):
    fresh = ba.solve(block, refine=REFINE, gauge=GAUGE, options=OPTS)
    plan = ba.analyze(block, REFINE, GAUGE, OPTS)
    # new observations on the same structure: the plan still fits
    moved = block.replace(obs_pixels=block.obs_pixels + 0.01)
    again = ba.solve(block, plan=plan)
    for a, b in zip(_params(fresh), _params(again)):
        np.testing.assert_array_equal(a, b)
    assert again.summary.execution == "stepped"
    other = ba.solve(moved, plan=plan, refine=REFINE)  # equal arguments beside it are fine
    assert other.summary.final_cost != fresh.summary.final_cost


def test_a_plan_of_another_structure_or_other_settings_is_refused(block):
    plan = ba.analyze(block, REFINE, GAUGE, OPTS)
    fewer = block.replace(obs_pixels=block.obs_pixels[:-1], obs_image=block.obs_image[:-1],
                          obs_point=block.obs_point[:-1],
                          obs_sigma_px=None if block.obs_sigma_px is None
                          else block.obs_sigma_px[:-1])
    with pytest.raises(ValueError, match="another structure"):
        ba.solve(fewer, plan=plan)
    with pytest.raises(ValueError, match="refine differs"):
        ba.solve(block, plan=plan, refine=ba.Refine(intrinsics=("f",)))
    with pytest.raises(ValueError, match="extra term"):
        ba.solve(block, plan=plan, terms=(object(),))


def test_every_execution_reaches_the_same_solution(block):
    stepped = ba.solve(block, refine=REFINE, gauge=GAUGE,
                       options=ba.SolveOptions(ftol=1e-12, covariance=False,
                                               execution="stepped"))
    fused = ba.solve(block, refine=REFINE, gauge=GAUGE,
                     options=ba.SolveOptions(ftol=1e-12, covariance=False, execution="fused"))
    assert (stepped.summary.execution, fused.summary.execution) == ("stepped", "fused")
    assert stepped.summary.iterations == fused.summary.iterations
    for a, b in zip(_params(stepped), _params(fused)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def test_an_execution_that_contradicts_the_devices_is_refused(block):
    with pytest.raises(ValueError, match="needs devices >= 2"):
        ba.solve(block, refine=REFINE, gauge=GAUGE,
                 options=ba.SolveOptions(execution="sharded"))
    with pytest.raises(ValueError, match="must be one of"):
        ba.SolveOptions(execution="threads")


def test_the_result_pieces_are_typed_records_that_serialise_as_before(block):
    import json

    from jaxcal._json import to_json
    from jaxcal.ba.records import IntrinsicGroup, PerImage, PosteriorCovariance

    res = ba.solve(block, refine=REFINE, gauge=GAUGE, options=ba.SolveOptions(ftol=1e-12))
    assert isinstance(res.per_image, PerImage) and isinstance(res.covariance, PosteriorCovariance)
    (grp,) = res.intrinsics_report
    assert isinstance(grp, IntrinsicGroup) and grp["sigma"] is grp.sigma
    np.testing.assert_array_equal(res.per_image["rms_px"], res.per_image.rms_px)
    assert set(res.per_image) == {"rms_px", "num_obs"}
    with pytest.raises(KeyError):
        res.per_image["nope"]
    rep = json.loads(json.dumps(res.report(), allow_nan=False))
    assert rep["intrinsics"][0]["names"] == list(grp.names)
    assert to_json(grp)["sigma"] == pytest.approx(np.asarray(grp.sigma).tolist())
    assert rep["execution"] == "stepped"


def test_pose_sigmas_propagate_the_pose_covariance_to_centres_and_rotations(block):
    from scipy.spatial.transform import Rotation

    res = ba.solve(block, refine=REFINE, gauge=GAUGE, options=ba.SolveOptions(ftol=1e-12))
    pos, rot = res.pose_sigmas()
    cc = res.camera_covariance()
    p = res.problem
    q = np.asarray(p.quat_wxyz)
    for i in range(p.num_images):
        lab = [f"image{i}.{n}" for n in ("wx", "wy", "wz", "tx", "ty", "tz")]
        if lab[0] not in cc["labels"]:
            assert np.all(np.isnan(pos[i])) and np.all(np.isnan(rot[i]))  # the held image
            continue
        j = [cc["labels"].index(s) for s in lab]
        S = cc["cov"][np.ix_(j, j)]
        R0 = Rotation.from_quat(np.r_[q[i, 1:], q[i, 0]]).as_matrix()

        def centre(z):
            R = Rotation.from_rotvec(z[:3]).as_matrix() @ R0
            return -R.T @ (p.translation[i] + z[3:])

        h = 1e-6
        J = np.stack([(centre(h * e) - centre(-h * e)) / (2 * h) for e in np.eye(6)], axis=1)
        np.testing.assert_allclose(pos[i], np.sqrt(np.diag(J @ S @ J.T)), rtol=1e-6)
        np.testing.assert_allclose(rot[i], np.degrees(np.sqrt(np.diag(S)[:3])), rtol=1e-12)
    assert np.sum(np.isnan(pos[:, 0])) >= 1  # the gauge holds the first pose


def test_point_sigmas_equal_the_per_point_covariance_for_every_point(block):
    res = ba.solve(block, refine=REFINE, gauge=GAUGE, options=ba.SolveOptions(ftol=1e-12))
    sig = res.point_sigmas(chunk_pairs=37)  # several chunks
    ref = np.sqrt(np.einsum("pii->pi", res.point_covariance(np.arange(block.num_points))))
    ok = np.isfinite(sig[:, 0])
    assert ok.sum() >= block.num_points - 2
    np.testing.assert_allclose(sig[ok], ref[ok], rtol=1e-10)
