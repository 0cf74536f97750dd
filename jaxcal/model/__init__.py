"""The data model: what a bundle adjustment is about, independent of how it is read or solved.

    BundleProblem   cameras, images (cam_from_world), points, observations, control, priors
    RigLayout       a rig problem's sensors and frames, whose composition is the image poses
    ControlPoints   surveyed points and their image observations, as a control file has them

Readers and writers (`jaxcal.io`) produce and consume these types, the solver (`jaxcal.ba`)
adjusts them; neither is needed to build one. Plain numpy, imported cheaply.
"""

from .control import ControlPoints as ControlPoints
from .problem import BundleProblem as BundleProblem
from .rig_layout import RigLayout as RigLayout
