"""Zhang's closed form and the homographies it starts from, against noise-free synthetic views
and cv2.initCameraMatrix2D / cv2.findHomography."""

import numpy as np
import pytest

from jaxcal.calib import Board, zhang


def _views(K, n=6, seed=0):
    """Noise-free pinhole projections of a 9x6 board under random tilted poses."""
    rng = np.random.default_rng(seed)
    obj = Board().object_points()
    out = []
    for _ in range(n):
        a, b, c = rng.uniform(-0.6, 0.6, 3)
        Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
        Rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
        R = Rx @ Ry @ Rz
        t = np.array([-0.1, -0.06, 0.5]) + rng.uniform(-0.05, 0.05, 3)
        pc = obj @ R.T + t
        uv = pc[:, :2] / pc[:, 2:] @ K[:2, :2].T + K[:2, 2]
        out.append((obj, uv, R, t))
    return out


K_TRUE = np.array([[800.0, 0, 330.0], [0, 790.0, 245.0], [0, 0, 1]])


def test_homography_reproduces_noise_free_projections():
    obj, uv, _, _ = _views(K_TRUE, 1)[0]
    H = zhang.homography(obj[:, :2], uv)
    np.testing.assert_allclose(zhang._apply_h(H, obj[:, :2]), uv, atol=1e-8)


def test_homography_matches_cv2_find_homography_on_noisy_points():
    cv2 = pytest.importorskip("cv2")
    obj, uv, _, _ = _views(K_TRUE, 1, seed=3)[0]
    uv = uv + np.random.default_rng(1).normal(0, 0.5, uv.shape)
    H = zhang.homography(obj[:, :2], uv)
    Hcv, _ = cv2.findHomography(obj[:, :2], uv, 0)
    np.testing.assert_allclose(zhang._apply_h(H, obj[:, :2]), zhang._apply_h(Hcv / Hcv[2, 2], obj[:, :2]),
                               atol=1e-3)


def test_zhang_recovers_the_true_intrinsics_from_noise_free_views():
    Hs = [zhang.homography(o[:, :2], uv) for o, uv, _, _ in _views(K_TRUE)]
    np.testing.assert_allclose(zhang.intrinsics_from_homographies(Hs), K_TRUE, atol=1e-5)
    K_skew = zhang.intrinsics_from_homographies(Hs, zero_skew=False)
    np.testing.assert_allclose(K_skew, K_TRUE, atol=1e-4)


def test_pose_from_homography_recovers_the_true_pose():
    o, uv, R, t = _views(K_TRUE, 1, seed=5)[0]
    R_est, t_est = zhang.pose_from_homography(K_TRUE, zhang.homography(o[:, :2], uv))
    np.testing.assert_allclose(R_est, R, atol=1e-8)
    np.testing.assert_allclose(t_est, t, atol=1e-8)


def test_focal_with_fixed_principal_point_matches_cv2_init_camera_matrix_2d():
    cv2 = pytest.importorskip("cv2")
    # cv2 holds the principal point at ((w-1)/2, (h-1)/2) = (319.5, 239.5).
    K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
    views = _views(K, 5, seed=2)
    Hs = [zhang.homography(o[:, :2], uv) for o, uv, _, _ in views]
    obj = [o.astype(np.float32) for o, _, _, _ in views]
    img = [uv.astype(np.float32) for _, uv, _, _ in views]
    K_cv = cv2.initCameraMatrix2D(obj, img, (640, 480))
    fx, fy = zhang.focal_from_homographies(Hs, 319.5, 239.5, aspect_ratio=1.0)
    assert abs(fx / K_cv[0, 0] - 1) < 1e-5 and abs(fy / K_cv[1, 1] - 1) < 1e-5
    assert abs(fx / 800 - 1) < 1e-6


def test_focal_on_the_opencv_samples_matches_cv2_init_camera_matrix_2d(sample_detections, board):
    cv2 = pytest.importorskip("cv2")
    obj = [board.object_points()[d.point_ids].astype(np.float32) for d in sample_detections]
    img = [d.pixels.astype(np.float32) for d in sample_detections]
    K_cv = cv2.initCameraMatrix2D(obj, img, (640, 480))
    Hs = [zhang.homography(o[:, :2], p) for o, p in zip(obj, img)]
    fx, _ = zhang.focal_from_homographies(Hs, 319.5, 239.5, aspect_ratio=1.0)
    assert abs(fx / K_cv[0, 0] - 1) < 0.005  # homographies differ only by cv2's own fitting


def test_full_zhang_on_the_samples_is_within_three_percent_of_the_final_focal(sample_detections, board, sample_result):
    Hs = [zhang.homography(board.object_points()[d.point_ids][:, :2], d.pixels) for d in sample_detections]
    K = zhang.intrinsics_from_homographies(Hs)
    fx, fy, _, _ = sample_result.pinhole()
    assert abs(K[0, 0] / fx - 1) < 0.03 and abs(K[1, 1] / fy - 1) < 0.03


def test_parallel_boards_give_a_clear_error():
    views = _views(K_TRUE, 1)
    H = zhang.homography(views[0][0][:, :2], views[0][1])
    with pytest.raises(ValueError, match="views"):
        zhang.intrinsics_from_homographies([H, H, H], zero_skew=False)
