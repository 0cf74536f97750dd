"""Camera-model tests of self-calibration (jaxcal.block.camera_model) on simulated blocks with
ground control whose true camera is known: a clearly significant k2 is found and kept, an
absent k2 and decentering are not added, the estimates agree with the simulation's truth.

Both blocks share one geometry (the same images, tie points and control, so one compiled
solver per camera model serves both): the block with k2 is simulated by make_control_block,
the block without it re-projects the same true points with k2 = 0 and adds the same noise. The
pincushion k2 > 0 only moves the points outward, so without it they stay inside the frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jaxcal.ba.result import project_all
from jaxcal.block.adjust import prepare_block
from jaxcal.block import camera_model as cm
from jaxcal.block.estimation import adjust_estimated
from jaxcal.camera import get_model, img_from_cam
from jaxcal.sim.control_block import SMALL_DESIGN, make_control_block

K2_TRUE = 0.1  # about 60 px at the image corners (f = 1000 px, r up to 0.9)
SEED = 2


def adjust(p, **kw):
    """The whole estimated adjustment; kw: refine_intrinsics for models with held parameters."""
    return adjust_estimated(p, snooping=False, **kw)


def _without_k2(cb):
    """The block `cb` re-projected with the truth's k2 = 0: (problem, control, truth intrinsics)."""
    names = get_model(cb.truth["model"]).param_names
    truth = cb.truth["intrinsics"].copy()
    truth[names.index("k2")] = 0.0
    true_state = cb.problem.replace(intrinsics=truth[None], quat_wxyz=cb.truth["quat_wxyz"],
                                    translation=cb.truth["translation"], points=cb.truth["points"])
    tie = project_all(true_state)[0] + (cb.problem.obs_pixels - cb.truth["obs_pixels"])
    image = {n: i for i, n in enumerate(cb.problem.image_names)}
    m_img = np.array([image[n] for n in cb.control.obs_image_name], np.int64)
    markers_state = true_state.replace(points=cb.truth["control_xyz"], obs_image=m_img,
                                       obs_point=np.asarray(cb.control.obs_point, np.int64),
                                       obs_pixels=cb.control.obs_pixels)
    markers = (project_all(markers_state)[0]
               + (cb.control.obs_pixels - cb.truth["marker_pixels"]))
    intr0 = np.asarray(cb.problem.intrinsics, np.float64).copy()
    intr0[:, names.index("k2")] = 0.0  # the start's relative error of a zero coefficient
    problem = cb.problem.replace(obs_pixels=tie, intrinsics=intr0)
    return problem, dataclasses.replace(cb.control, obs_pixels=markers), truth


@pytest.fixture(scope="module")
def blocks():
    cam = dataclasses.replace(SMALL_DESIGN.camera, k2=K2_TRUE, p1=0.0, p2=0.0, model="RADIAL")
    cb = make_control_block(seed=SEED, design=dataclasses.replace(SMALL_DESIGN, camera=cam))
    with_k2 = prepare_block(cb.problem, cb.control, None, marker_sigma_px=1.0)
    problem, control, truth = _without_k2(cb)
    without = prepare_block(problem, control, None, marker_sigma_px=1.0)
    return dict(with_k2=(with_k2, cb.truth["intrinsics"]), without_k2=(without, truth))


@pytest.fixture(scope="module")
def auto_with_k2(blocks):
    return cm.select_camera_model(blocks["with_k2"][0], adjust)


@pytest.fixture(scope="module")
def auto_without_k2(blocks):
    return cm.select_camera_model(blocks["without_k2"][0], adjust)


def _estimate(res, name):
    """(value, sigma) of parameter `name` of the used model (its first intrinsic group)."""
    rep = res["estimation"].run.result.intrinsics_report[0]
    j = list(rep["names"]).index(name)
    return float(rep["values"][j]), float(rep["sigma"][j])


def test_auto_keeps_a_significant_k2(auto_with_k2):
    res = auto_with_k2
    assert res["test_model"] == "BROWN"
    assert res["tested"]["k2"]["significant"]
    assert abs(res["tested"]["k2"]["t"]) > 2 * res["critical_t"]
    assert "k2" in get_model(res["used"]).param_names
    k2, sigma = _estimate(res, "k2")
    assert abs(k2 - K2_TRUE) < 4 * sigma
    # SIMPLE_RADIAL was tried first and leaves a pattern the used model removes
    first, last = res["candidates"][0], res["candidates"][-1]
    assert first["name"] == "SIMPLE_RADIAL" and last["name"] == res["used"]
    assert first["pattern_px"] > 2 * last["pattern_px"]
    assert first["check_rmse_m"]["z"] > last["check_rmse_m"]["z"]
    assert first["check_rmse_m"] is not None and set(first["check_rmse_m"]) == {"x", "y", "z"}
    assert "k2" in last["significant_params"]
    assert not any("systematic pattern" in w for w in res["warnings"])


def test_auto_leaves_out_absent_decentering(auto_without_k2, blocks):
    res = auto_without_k2
    truth = blocks["without_k2"][1]
    assert res["test_model"] == "BROWN"
    for name in ("p1", "p2"):
        assert not res["tested"][name]["significant"], res["tested"]
    assert not {"p1", "p2"} & set(get_model(res["used"]).param_names)
    assert res["used"] in ("SIMPLE_RADIAL", "RADIAL")
    names = get_model(res["used"]).param_names
    k1 = "k" if "k" in names else "k1"
    value, sigma = _estimate(res, k1)
    assert abs(value - truth[3]) < 4 * sigma
    f, sigma_f = _estimate(res, "f")
    assert abs(f - truth[0]) < 4 * sigma_f


def test_auto_returns_the_used_model_consistently(auto_without_k2, blocks):
    res = auto_without_k2
    model = get_model(res["used"])
    prep = res["prep"]
    assert prep.problem.model == prep.initial.model == res["used"]
    assert res["estimation"].run.result.problem.model == res["used"]
    n_cam = prep.problem.num_cameras
    assert res["initial_intrinsics"].shape == (n_cam, model.num_params)
    assert prep.problem.intrinsic_prior_mean.shape == (n_cam, model.num_params)
    assert prep.problem.intrinsic_prior_cov.shape == (n_cam, model.num_params, model.num_params)
    assert np.all(np.isinf(np.diagonal(prep.problem.intrinsic_prior_cov, axis1=1, axis2=2)))
    assert set(res["tested"]) == {"k2", "k3", "p1", "p2", "b1", "b2"}
    for c in res["candidates"]:
        assert set(c) == {"name", "significant_params", "check_rmse_m", "t_stats", "pattern_px",
                          "steps"}
        assert c["steps"] > 0


def test_an_imposed_model_is_converted_and_adjusted_once(blocks):
    prep, truth = blocks["without_k2"]
    res = cm.select_camera_model(prep, adjust, camera_model="SIMPLE_RADIAL")
    assert res["used"] == "SIMPLE_RADIAL" and len(res["candidates"]) == 1
    assert res["test_model"] is None
    assert res["prep"].problem.intrinsics.shape == (1, 4)
    assert res["prep"].problem.intrinsic_prior_cov.shape == (1, 4, 4)
    assert set(res["tested"]) == set()  # SIMPLE_RADIAL has none of the tested parameters
    k, sigma = _estimate(res, "k")
    assert abs(k - truth[3]) < 4 * sigma


def test_an_unknown_model_is_refused(blocks):
    with pytest.raises(ValueError, match="Unknown camera model"):
        cm.select_camera_model(blocks["without_k2"][0], adjust, camera_model="OPENCVV")


def test_brown_conversion_reproduces_opencv_exactly():
    w, h = 1500.0, 1000.0
    opencv = np.array([1002.0, 998.0, 752.0, 497.0, -0.02, 0.015, 3e-4, -2e-4])
    brown = cm._convert_params("OPENCV", opencv, "BROWN", w, h)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.7, 0.7, (50, 2)), np.ones(50)])
    a, _ = img_from_cam("OPENCV", opencv, pts)
    b, _ = img_from_cam("BROWN", brown, pts)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-9)
    np.testing.assert_allclose(cm._convert_params("BROWN", brown, "OPENCV", w, h), opencv,
                               rtol=1e-12, atol=1e-12)
