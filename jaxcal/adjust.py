"""Moved to `jaxcal.workflows.adjust`; these names stay importable from here for existing scripts."""

from .workflows.adjust import FAR_POINT_FACTOR as FAR_POINT_FACTOR
from .workflows.adjust import AdjustOutcome as AdjustOutcome
from .workflows.adjust import adjust_file as adjust_file
from .workflows.adjust import build_report as build_report
from .workflows.adjust import choose_gauge as choose_gauge
from .workflows.adjust import default_refine_intrinsics as default_refine_intrinsics
from .workflows.adjust import input_kind as input_kind
from .workflows.adjust import read_problem as read_problem
from .workflows.adjust import weak_points as weak_points
from .workflows.adjust import write_problem as write_problem
