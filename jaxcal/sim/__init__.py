"""UAV block simulator and dome-effect experiments (see block.py, dome.py, montecarlo.py)."""

from .terrain import Terrain as Terrain
from .block import BlockDesign as BlockDesign
from .block import CameraSpec as CameraSpec
from .block import NoiseSpec as NoiseSpec
from .block import SimBlock as SimBlock
from .block import simulate_block as simulate_block
from .block import make_problem as make_problem
from .block import draw_noise as draw_noise
from .precal import CheckerboardSession as CheckerboardSession
from .precal import PreCalibration as PreCalibration
from .dome import Scenario as Scenario
from .dome import run_scenario as run_scenario
