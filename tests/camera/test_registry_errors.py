"""Bad input fails early with messages that say what, where and how to fix."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.camera import (CameraModel, cam_from_img, cam_ray_from_img, get_model, img_from_cam,
                           list_models, register_model)


def test_unknown_model_name_lists_the_valid_names():
    with pytest.raises(ValueError) as e:
        get_model("OPENCVV")
    msg = str(e.value)
    assert "'OPENCVV'" in msg
    for m in list_models():
        assert repr(m.name) in msg


def test_wrong_parameter_count_names_model_and_expected_parameters():
    with pytest.raises(ValueError) as e:
        img_from_cam("OPENCV", np.ones(5), np.array([0.0, 0.0, 1.0]))
    msg = str(e.value)
    assert "'OPENCV'" in msg and "8" in msg
    assert "['fx', 'fy', 'cx', 'cy', 'k1', 'k2', 'p1', 'p2']" in msg
    with pytest.raises(ValueError, match="FISHEYE"):
        cam_from_img("OPENCV_FISHEYE", np.ones(4), np.zeros(2))


def test_non_finite_parameters_are_rejected_naming_the_parameter():
    p = np.array([500.0, 500.0, 320.0, 240.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"k1"):
        img_from_cam("OPENCV", p, np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match=r"NaN/inf"):
        cam_ray_from_img("OPENCV", p, np.array([1.0, 2.0]))


def test_non_finite_pixels_are_rejected_by_cam_from_img_and_flagged_by_cam_ray_from_img():
    p = np.array([500.0, 500.0, 320.0, 240.0])
    pix = np.array([[1.0, 2.0], [np.inf, 3.0]])
    with pytest.raises(ValueError, match=r"pixels contains NaN/inf at index \(1, 0\)"):
        cam_from_img("PINHOLE", p, pix)
    rays, valid = cam_ray_from_img("PINHOLE", p, pix)
    assert list(np.asarray(valid)) == [True, False]
    assert np.isfinite(np.asarray(rays)).all()


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match=r"points_cam must have shape \(\.\.\., 3\)"):
        img_from_cam("PINHOLE", np.ones(4), np.ones((5, 2)))
    with pytest.raises(ValueError, match=r"pixels must have shape \(\.\.\., 2\)"):
        cam_from_img("PINHOLE", np.ones(4), np.ones((5, 3)))


def test_registering_a_name_twice_is_an_error():
    m = get_model("PINHOLE")
    with pytest.raises(ValueError, match="already registered"):
        register_model(CameraModel(name="PINHOLE", param_names=m.param_names,
                                   project=m.project, unproject=m.unproject))


def test_unknown_parameter_name_lists_the_model_parameters():
    with pytest.raises(ValueError, match=r"no parameter 'k3'.*\['f', 'cx', 'cy', 'k'\]"):
        get_model("SIMPLE_RADIAL").index("k3")


def test_models_are_hashable_and_usable_as_static_jit_arguments():
    import jax

    m = get_model("OPENCV")
    assert hash(m) == hash(get_model("OPENCV")) and m == get_model("OPENCV")
    f = jax.jit(lambda model, p, x: model.project(p, x)[0], static_argnums=0)
    uv = f(m, np.array([500.0, 500.0, 320.0, 240.0, 0, 0, 0, 0]), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(np.asarray(uv), [320.0, 240.0])


def test_float32_inputs_stay_float32_and_close_to_float64():
    """Smoke test for silent up/down-casts (float32 carries no accuracy promise)."""
    p = np.array([500.0, 505.0, 320.5, 240.25, -0.2, 0.05, 1e-3, -5e-4])
    x = np.array([[0.1, -0.2, 1.0], [0.3, 0.2, 2.0]])
    uv32, _ = img_from_cam("OPENCV", p.astype(np.float32), x.astype(np.float32))
    uv64, _ = img_from_cam("OPENCV", p, x)
    assert uv32.dtype == np.float32 and uv64.dtype == np.float64
    np.testing.assert_allclose(np.asarray(uv32), np.asarray(uv64), atol=1e-3)
    xy32 = cam_from_img("OPENCV", p.astype(np.float32), np.asarray(uv32))
    assert xy32.dtype == np.float32
    np.testing.assert_allclose(np.asarray(xy32), x[:, :2] / x[:, 2:], atol=1e-5)
