"""calibrate_handeye against simulation truth and cv2.calibrateHandEye: on noise-free stations
the adjustment started 1 deg / 1 cm off lands on the truth (and on OpenCV's closed form) to
1e-9; with 0.5 px corners and 0.1 mm / 0.01 deg robot noise the truth lies within 3 posterior
sigma; a station with a corrupted robot pose is flagged and, left out, no longer biases X."""

import numpy as np
import pytest

from jaxcal.handeye.adjust import BLOCK_LABELS, calibrate_handeye
from tests.handeye.helpers import block_errors, corner_set, perturbed_start, rotation_error, session

cv2 = pytest.importorskip("cv2")


def _solve(s, **kw):
    return calibrate_handeye((s.robot_rotation, s.robot_translation), corner_set(s), (s.model, s.params),
                             eye_to_hand=s.eye_to_hand, **kw)


MODES = pytest.mark.parametrize("eye_to_hand", [False, True], ids=["eye_in_hand", "eye_to_hand"])


@MODES
def test_noise_free_solve_hits_the_truth_and_cv2(eye_to_hand):
    s = session(seed=11, noise_px=0.0, robot_sigma_deg=0.0, robot_sigma_m=0.0, eye_to_hand=eye_to_hand)
    r = _solve(s, start=perturbed_start(s), corner_sigma_px=0.5)
    assert r.converged, r.summary.brief()
    assert r.start == "perturbed"
    err = block_errors(r, s)
    assert np.max(np.abs(err)) < 1e-9, dict(zip(BLOCK_LABELS, err))
    # OpenCV's closed form on the same data (its inputs: robot poses, inverted for eye to hand
    # as OpenCV's documentation says, and the true board views)
    rR, rt = s.robot_rotation, s.robot_translation
    if eye_to_hand:
        rR, rt = np.swapaxes(rR, 1, 2), -np.einsum("nji,nj->ni", rR, rt)
    for method in (cv2.CALIB_HAND_EYE_TSAI, cv2.CALIB_HAND_EYE_DANIILIDIS):
        R, t = cv2.calibrateHandEye(list(rR), list(rt[:, :, None]),
                                    list(s.cam_rotation_true), list(s.cam_translation_true[:, :, None]),
                                    method=method)
        assert np.max(np.abs(R - r.x_rotation)) < 1e-9
        assert np.max(np.abs(t.ravel() - r.x_translation)) < 1e-9
    assert r.rms_px < 1e-8
    assert r.stations_used == s.names


@MODES
def test_noisy_truth_within_three_posterior_sigma(eye_to_hand):
    s = session(seed=3, eye_to_hand=eye_to_hand)
    r = _solve(s)
    assert r.converged, r.summary.brief()
    err = block_errors(r, s)
    z = err / r.sigma
    assert np.all(np.abs(z) < 3.0), dict(zip(BLOCK_LABELS, np.round(z, 2)))
    # the adjustment explains the data as simulated: sigma0 ~ 1, RMS ~ 0.5 px sqrt(2)
    assert 0.85 < r.sigma0 < 1.15
    assert 0.6 < r.rms_px < 0.8
    assert not any(st.flagged for st in r.stations)
    corr = r.correlation
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)
    assert np.all(np.abs(corr) <= 1 + 1e-12)
    # the closed forms are scored and the best one started the solve
    assert r.start == min(r.closed_forms, key=lambda f: f.rms_px).method


def test_corrupted_station_is_flagged_and_left_out():
    s = session(seed=4)
    bad = 5
    s.robot_translation[bad] += np.array([0.002, -0.001, 0.0])  # 2.2 mm, 22 robot sigma
    r = _solve(s)
    flagged = [st.name for st in r.stations if st.flagged]
    assert flagged == [s.names[bad]]
    r2 = _solve(s, reject_outliers=True)
    assert r2.converged
    assert r2.stations_used == [n for n in s.names if n != s.names[bad]]
    e1 = np.linalg.norm(r.x_translation - s.x_translation)
    e2 = np.linalg.norm(r2.x_translation - s.x_translation)
    assert e2 < 0.5 * e1 and e2 < 3 * np.linalg.norm(r2.sigma[3:6])
    assert np.linalg.norm(rotation_error(r2.x_rotation, s.x_rotation)) < 3 * np.linalg.norm(r2.sigma[:3])
