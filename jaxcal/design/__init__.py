"""Design before you shoot: printable calibration targets (`target`) and calibration-session
planning (`calibration_plan`)."""

from .calibration_plan import CalibrationPlan as CalibrationPlan
from .calibration_plan import PlannedPose as PlannedPose
from .calibration_plan import monte_carlo as monte_carlo
from .calibration_plan import next_best_pose as next_best_pose
from .calibration_plan import plan_calibration as plan_calibration
from .calibration_plan import predict as predict
from .target import TargetSheet as TargetSheet
from .target import make_target as make_target
from .target import write_target as write_target
