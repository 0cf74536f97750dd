"""Moved to `jaxcal.model.problem`; these names stay importable from here for existing scripts."""

from ..model.problem import BundleProblem as BundleProblem
from ..model.problem import Cameras as Cameras
from ..model.problem import CheckPoints as CheckPoints
from ..model.problem import Control as Control
from ..model.problem import GroundControl as GroundControl
from ..model.problem import Images as Images
from ..model.problem import IntrinsicPriors as IntrinsicPriors
from ..model.problem import Observations as Observations
from ..model.problem import PositionPriors as PositionPriors
