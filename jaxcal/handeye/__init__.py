"""Hand-eye calibration as a constrained bundle adjustment.

A camera on a robot arm (eye in hand) or fixed beside it (eye to hand) and a board: one
adjustment of the board corners' reprojection errors with the robot poses as measured data
(their noise as priors), started from the best of OpenCV's five closed forms. See
`closed_form` for the conventions, `term` for the loop-closure residual and `adjust` for
`calibrate_handeye`.
"""

from .adjust import HandEyeResult as HandEyeResult
from .adjust import calibrate_handeye as calibrate_handeye
from .closed_form import METHODS as METHODS
from .closed_form import best_closed_form as best_closed_form
from .closed_form import closed_forms as closed_forms
from .inputs import RobotPoses as RobotPoses
from .inputs import read_robot_poses as read_robot_poses
from .outputs import run_handeye as run_handeye
from .outputs import write_handeye as write_handeye
from .simulate import simulate_handeye as simulate_handeye
