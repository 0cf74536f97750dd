"""OpenCV's five hand-eye closed forms (and the two robot-world ones) through jaxcal.handeye.closed_form recover a simulated
truth on noise-free data (both set-ups), and the input checks refuse degenerate stations,
millimetres and non-orthonormal rotations with messages that name the row."""

import numpy as np
import pytest

from jaxcal.handeye import closed_form as cf
from jaxcal.handeye.inputs import as_robot_poses, check_rotation_axes, check_units, read_robot_poses
from jaxcal.handeye.simulate import simulate_handeye

pytest.importorskip("cv2")


@pytest.mark.parametrize("eye_to_hand", [False, True], ids=["eye_in_hand", "eye_to_hand"])
def test_closed_forms_hit_the_truth_on_noise_free_stations(eye_to_hand):
    s = simulate_handeye(10, seed=2, eye_to_hand=eye_to_hand, noise_px=0.0, robot_sigma_deg=0.0,
                         robot_sigma_m=0.0)
    forms = cf.closed_forms(s.robot_rotation, s.robot_translation, s.cam_rotation_true,
                            s.cam_translation_true, eye_to_hand, methods=cf.ALL_METHODS)
    assert [f.method for f in forms] == list(cf.METHODS) + ["shah", "li"]
    for f in forms:
        np.testing.assert_allclose(f.x_rotation, s.x_rotation, atol=1e-9, err_msg=f.method)
        np.testing.assert_allclose(f.x_translation, s.x_translation, atol=1e-9, err_msg=f.method)
        np.testing.assert_allclose(f.y_rotation, s.y_rotation, atol=1e-9, err_msg=f.method)
        np.testing.assert_allclose(f.y_translation, s.y_translation, atol=1e-9, err_msg=f.method)
    # the truth predicts the true views exactly (the loop B = Y C^-1 X^-1 / X C Y^-1)
    R, t = cf.predicted_views(s.x_rotation, s.x_translation, s.y_rotation, s.y_translation,
                              s.robot_rotation, s.robot_translation, eye_to_hand)
    np.testing.assert_allclose(R, s.cam_rotation_true, atol=1e-12)
    np.testing.assert_allclose(t, s.cam_translation_true, atol=1e-12)


def test_best_closed_form_scores_reprojection_rms():
    s = simulate_handeye(10, seed=3, noise_px=0.5)
    n, m = s.pixels.shape[:2]
    obj = np.tile(s.object_points, (n, 1))
    station = np.repeat(np.arange(n), m)
    best, forms = cf.best_closed_form(s.robot_rotation, s.robot_translation, s.cam_rotation_true,
                                      s.cam_translation_true, s.model, s.params, obj, station,
                                      s.pixels.reshape(-1, 2))
    assert best.rms_px == min(f.rms_px for f in forms)
    assert 0.3 < best.rms_px < 5.0  # the 0.5 px noise plus what the robot noise adds


def test_single_axis_stations_are_degenerate():
    ang = np.radians([0, 20, 45, 70])
    R = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]] for a in ang])
    with pytest.raises(ValueError, match="degenerate.*one axis"):
        check_rotation_axes(R, ["a", "b", "c", "d"])
    with pytest.raises(ValueError, match="degenerate with 2 station"):
        check_rotation_axes(R[:2], ["a", "b"])
    s = simulate_handeye(6, seed=4)
    check_rotation_axes(s.robot_rotation, s.names)  # varied stations pass


def test_millimetres_are_refused():
    s = simulate_handeye(6, seed=5)
    poses = as_robot_poses((s.robot_rotation, s.robot_translation * 1000))
    with pytest.raises(ValueError, match="millimetres"):
        check_units(poses)
    # robot in metres but the board (and so the views) in millimetres
    check_units(as_robot_poses((s.robot_rotation, s.robot_translation)), s.cam_translation_true)
    with pytest.raises(ValueError, match="different units"):
        check_units(as_robot_poses((s.robot_rotation, s.robot_translation)), s.cam_translation_true * 1000)


def test_non_orthonormal_rotations_name_the_row(tmp_path):
    s = simulate_handeye(5, seed=6)
    R = s.robot_rotation.copy()
    R[3] *= 1.01
    with pytest.raises(ValueError, match=r"robot_poses\[3\].*not orthonormal"):
        as_robot_poses((R, s.robot_translation))
    p = tmp_path / "poses.csv"
    p.write_text("image,qw,qx,qy,qz,tx,ty,tz\na,1,0,0,0,0.1,0.2,0.3\nb,0.9,0.1,0,0,0.1,0.2,0.3\n")
    with pytest.raises(ValueError, match=r"poses.csv:3: image 'b': the rotation is not orthonormal"):
        read_robot_poses(p)
    p.write_text("image,qw,qx,qy,qz,tx,ty\na,1,0,0,0,0.1,0.2\n")
    with pytest.raises(ValueError, match=r"poses.csv:1: missing column\(s\) tz"):
        read_robot_poses(p)
