"""Camera models as pure JAX functions plus a registry (see _registry.py, _project.py)."""

from ._registry import CameraModel as CameraModel
from ._registry import get_model as get_model
from ._registry import list_models as list_models
from ._registry import register_model as register_model
from ._project import img_from_cam as img_from_cam
from ._project import cam_from_img as cam_from_img
from ._project import cam_ray_from_img as cam_ray_from_img
from ._project import img_from_cam_jacobians as img_from_cam_jacobians
from ._project import shift_pixel_origin as shift_pixel_origin
from ._project import perspective_model as perspective_model
from ._project import fisheye_model as fisheye_model
from ._project import invert_2d as invert_2d
from . import _models  # noqa: F401  (registers every model)
from . import conversions as conversions  # noqa: E402
