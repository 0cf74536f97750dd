"""Camera models as pure JAX functions plus a registry (see _registry.py, _project.py).

Models (parameter order in code, ``jaxcal models`` prints it):

* COLMAP's 18 (pycolmap 4.x names and order): SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL,
  OPENCV, FULL_OPENCV, FOV, SIMPLE_DIVISION, DIVISION, EUCM (plane: cam_from_img -> x/z, y/z),
  OPENCV_FISHEYE, SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE, THIN_PRISM_FISHEYE,
  RAD_TAN_THIN_PRISM_FISHEYE, SIMPLE_FISHEYE, FISHEYE, EQUIRECTANGULAR (unit rays).
* OPENCV_FULL14 (cv2.projectPoints, 14 distCoeffs), METASHAPE_FRAME (Agisoft frame camera; image
  size carried as metadata params), BROWN (Brown-Conrady/Fraser, forward form, px units),
  BAL (Snavely, looks down -z), MEI (Mei's unified omnidirectional model, OpenCV omnidir's
  xi, K, D; unit rays), OCAM (Scaramuzza's OCamCalib polynomial; unit rays).

Entry points (batched, numpy or jax in): ``img_from_cam(name, params, points_cam) -> (pixels,
valid)``, ``cam_from_img(name, params, pixels)``, ``cam_ray_from_img(name, params, pixels) ->
(unit rays, valid)``, ``img_from_cam_jacobians``; conversions between parameterisations in
`jaxcal.camera.conversions`, OpenCV K/distCoeffs in `jaxcal.io.opencv`.
"""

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
