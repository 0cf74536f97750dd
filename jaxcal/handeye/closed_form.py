"""OpenCV's hand-eye closed forms, and the start of the adjustment picked from them.

Conventions (both set-ups; all transforms b_from_a map points of frame a into frame b):

* eye in hand: the camera rides on the gripper, the board is fixed in the robot's base.
  B_s = base_from_gripper (robot, measured), C_s = cam_from_board (board view), and
  X = gripper_from_camera, Y = base_from_board:  B_s = Y C_s^-1 X^-1.
* eye to hand: the camera is fixed in the base, the board rides on the gripper.
  X = base_from_camera, Y = gripper_from_board:  B_s = X C_s Y^-1.

`cv2.calibrateHandEye` (Tsai 1989, Park 1994, Horaud 1995, Andreff 1999, Daniilidis 1999)
solves AX = XB for X from the robot and board motions; eye to hand passes the inverted robot
poses (gripper_from_base), as OpenCV's documentation says. Y follows from X by averaging
Y_s = B_s X C_s (eye in hand) or B_s^-1 X C_s (eye to hand) over the stations (rotation: the
nearest rotation to the mean matrix, by SVD; translation: the mean).
`cv2.calibrateRobotWorldHandEye` (Shah 2013, Li 2010) gives X and Y together.
`best_closed_form` runs all seven (`ALL_METHODS`) and keeps the pair whose predicted views
C_s(X, Y, B_s) reproject the board corners with the lowest RMS (px): the adjustment's start.
"""

from __future__ import annotations

import dataclasses

import numpy as np

METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
ROBOT_WORLD_METHODS = ("shah", "li")  # cv2.calibrateRobotWorldHandEye: X and Y at once


@dataclasses.dataclass
class ClosedForm:
    """One closed form's X and Y ((3, 3) rotation, (3,) translation m each) and the RMS (px) of
    the corners reprojected through the views it predicts (nan when not evaluated)."""

    method: str
    x_rotation: np.ndarray
    x_translation: np.ndarray
    y_rotation: np.ndarray
    y_translation: np.ndarray
    rms_px: float = float("nan")


def _cv2_method(name: str) -> int:
    import cv2

    return {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
            "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
            "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}[name]


def _inv(R, t):
    Rt = np.swapaxes(R, -1, -2)
    return Rt, -np.einsum("...ij,...j->...i", Rt, t)


def _compose(Ra, ta, Rb, tb):
    """a @ b for (batched) rigid transforms."""
    return Ra @ Rb, np.einsum("...ij,...j->...i", Ra, tb) + ta


ALL_METHODS = METHODS + ROBOT_WORLD_METHODS


def nearest_rotation(M) -> np.ndarray:
    """The rotation closest to M (3, 3) in the Frobenius norm (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def hand_eye_x(method, robot_R, robot_t, cam_R, cam_t, eye_to_hand=False):
    """X (R (3, 3), t (3,)) by one of OpenCV's five closed forms (see module docstring).
    robot_*: base_from_gripper (n, 3, 3), (n, 3) m; cam_*: cam_from_board."""
    import cv2

    rR, rt = np.asarray(robot_R, np.float64), np.asarray(robot_t, np.float64)
    if eye_to_hand:
        rR, rt = _inv(rR, rt)
    R, t = cv2.calibrateHandEye(list(rR), list(rt[:, :, None]), list(np.asarray(cam_R, np.float64)),
                                list(np.asarray(cam_t, np.float64)[:, :, None]),
                                method=_cv2_method(method))
    return np.asarray(R, np.float64), np.asarray(t, np.float64).ravel()


def robot_world_xy(method, robot_R, robot_t, cam_R, cam_t, eye_to_hand=False):
    """X, Y ((R, t) each) by cv2.calibrateRobotWorldHandEye ("shah" or "li"). It solves
    cam_from_world = cam_from_gripper gripper_from_base base_from_world; eye in hand the world
    is the board (X^-1 = cam_from_gripper, Y^-1 = board_from_base); eye to hand the roles of
    camera and board swap (world = camera, "cam" = board: X^-1 = cam_from_base, Y^-1 =
    board_from_gripper)."""
    import cv2

    flag = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}[method]
    gR, gt = _inv(np.asarray(robot_R, np.float64), np.asarray(robot_t, np.float64))  # gripper_from_base
    wR, wt = np.asarray(cam_R, np.float64), np.asarray(cam_t, np.float64)
    if eye_to_hand:
        wR, wt = _inv(wR, wt)  # board_from_cam
    bwR, bwt, gcR, gct = cv2.calibrateRobotWorldHandEye(list(wR), list(wt[:, :, None]), list(gR),
                                                        list(gt[:, :, None]), method=flag)
    xR, xt = _inv(np.asarray(gcR, np.float64), np.asarray(gct, np.float64).ravel())
    yR, yt = _inv(np.asarray(bwR, np.float64), np.asarray(bwt, np.float64).ravel())
    if eye_to_hand:
        xR, xt, yR, yt = yR, yt, xR, xt
    return (xR, xt), (yR, yt)


def y_from_x(x_R, x_t, robot_R, robot_t, cam_R, cam_t, eye_to_hand=False):
    """Y (R, t) averaged over the stations given X (see module docstring)."""
    bR, bt = np.asarray(robot_R, np.float64), np.asarray(robot_t, np.float64)
    if eye_to_hand:
        bR, bt = _inv(bR, bt)
    R, t = _compose(*_compose(bR, bt, x_R, x_t), np.asarray(cam_R), np.asarray(cam_t))
    return nearest_rotation(R.sum(0)), t.mean(0)


def predicted_views(x_R, x_t, y_R, y_t, robot_R, robot_t, eye_to_hand=False):
    """cam_from_board (R (n, 3, 3), t (n, 3)) implied by X, Y and the robot poses:
    X^-1 B_s^-1 Y (eye in hand) or X^-1 B_s Y (eye to hand)."""
    bR, bt = np.asarray(robot_R, np.float64), np.asarray(robot_t, np.float64)
    if not eye_to_hand:
        bR, bt = _inv(bR, bt)
    xiR, xit = _inv(x_R, x_t)
    return _compose(*_compose(xiR, xit, bR, bt), y_R, y_t)


def closed_forms(robot_R, robot_t, cam_R, cam_t, eye_to_hand=False, methods=METHODS):
    """All of OpenCV's closed forms: list of ClosedForm (rms_px not evaluated)."""
    out = []
    for m in methods:
        if m in ROBOT_WORLD_METHODS:
            (xR, xt), (yR, yt) = robot_world_xy(m, robot_R, robot_t, cam_R, cam_t, eye_to_hand)
        else:
            xR, xt = hand_eye_x(m, robot_R, robot_t, cam_R, cam_t, eye_to_hand)
            yR, yt = y_from_x(xR, xt, robot_R, robot_t, cam_R, cam_t, eye_to_hand)
        out.append(ClosedForm(m, xR, xt, yR, yt))
    return out


def best_closed_form(robot_R, robot_t, cam_R, cam_t, model, params, object_points, obs_station,
                     obs_pixels, eye_to_hand=False, methods=None):
    """(best ClosedForm, all ClosedForms): the closed forms (default ALL_METHODS) scored by the reprojection RMS
    (px) of the corners (object_points (n_obs, 3) board m, obs_station (n_obs,), obs_pixels
    (n_obs, 2), camera `model`/`params`) through the views each predicts. A closed form that
    puts corners behind the camera or gives non-finite values scores inf."""
    from ..calib._refine import project_views

    methods = ALL_METHODS if methods is None else methods
    forms = closed_forms(robot_R, robot_t, cam_R, cam_t, eye_to_hand, methods)
    for f in forms:
        R, t = predicted_views(f.x_rotation, f.x_translation, f.y_rotation, f.y_translation,
                               robot_R, robot_t, eye_to_hand)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            f.rms_px = float("inf")
            continue
        uv, valid = project_views(model, params, R, t, object_points, obs_station)
        r = uv - obs_pixels
        f.rms_px = float(np.sqrt(np.sum(r * r) / len(r))) if np.all(valid) else float("inf")
    best = min(forms, key=lambda f: (not np.isfinite(f.rms_px), f.rms_px))
    return best, forms
