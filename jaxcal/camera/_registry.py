"""Camera-model specs and the registry.

A model is a frozen, hashable `CameraModel` (usable as a static jit argument) holding its
parameter names in order and two pure single-point functions:

* ``project(params, point_cam) -> (pixel, valid)``: camera frame -> pixel. No pixel-origin
  shift is applied: u = fx * x_distorted + cx, with whatever origin the parameters were
  estimated in (COLMAP: centre of the top-left pixel at (0.5, 0.5); OpenCV: at (0, 0)).
* ``unproject(params, pixel) -> ray``: pixel -> normalized point on the z = 1 plane (``ray_kind
  == "plane"``) or a unit ray (``ray_kind == "unit"``, fisheye / equirectangular models whose
  domain reaches or exceeds 90 degrees off-axis).
* optional ``cam_ray(params, pixel) -> unit ray (3,)``; derived from ``unproject`` when absent.

Parameter groups: ``focal_names``, ``principal_point_names``, ``metadata_names`` (fixed image
size carried in the vector, e.g. EQUIRECTANGULAR's w, h -- never refine these) and the rest,
``extra_names`` (distortion).

Batching, jit and autodiff are added once for every model in ``_project.py``. This module imports
no model: the model files register themselves when `jaxcal.camera` (its ``__init__``, through
``_models``) imports them, which happens before any of its modules can be used.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

_REGISTRY: dict[str, "CameraModel"] = {}


@dataclasses.dataclass(frozen=True, eq=False)
class CameraModel:
    """Spec of one camera model. Identity-hashed: there is one instance per registered name."""

    name: str
    param_names: tuple[str, ...]
    project: Callable = dataclasses.field(repr=False)
    unproject: Callable = dataclasses.field(repr=False)
    ray_kind: str = "plane"  # "plane": (x, y) on z=1; "unit": (x, y, z) unit ray
    focal_names: tuple[str, ...] = ("f",)
    principal_point_names: tuple[str, ...] = ("cx", "cy")
    doc: str = ""
    # initial_params(width, height, focal_px) -> np.ndarray; default: focal(s), centre, zeros.
    initial: Callable | None = dataclasses.field(default=None, repr=False)
    metadata_names: tuple[str, ...] = ()
    """Parameters that are fixed metadata (image width/height in px), not estimable."""
    source: str = "COLMAP"
    """Where the definition comes from: "COLMAP", "OpenCV", "Metashape", "BAL"."""
    cam_ray: Callable | None = dataclasses.field(default=None, repr=False)
    """Optional (params, pixel) -> unit ray (3,); default derived from ``unproject``."""
    beyond_hemisphere: bool = False
    """True when the domain reaches past 90 degrees off-axis (fisheye, EUCM with alpha > 0.5,
    division with k < 0, equirectangular): use ``cam_ray_from_img`` for those rays."""

    @property
    def num_params(self) -> int:
        return len(self.param_names)

    @property
    def extra_names(self) -> tuple[str, ...]:
        """Parameters other than focal lengths and principal point (the distortion)."""
        skip = set(self.focal_names) | set(self.principal_point_names) | set(self.metadata_names)
        return tuple(n for n in self.param_names if n not in skip)

    def index(self, name: str) -> int:
        """Position of parameter `name`; ValueError listing the valid names otherwise."""
        try:
            return self.param_names.index(name)
        except ValueError:
            raise ValueError(
                f"Camera model {self.name!r} has no parameter {name!r}; "
                f"its parameters are {list(self.param_names)}."
            ) from None

    def initial_params(self, width: int, height: int, focal_px: float) -> np.ndarray:
        """A sensible start: focal length(s) `focal_px`, principal point at the image centre
        (COLMAP convention, width/2, height/2), distortion zero."""
        if self.initial is not None:
            return np.asarray(self.initial(width, height, focal_px), dtype=np.float64)
        p = np.zeros(self.num_params)
        for n in self.focal_names:
            p[self.index(n)] = focal_px
        for n, v in zip(self.metadata_names, (width, height)):
            p[self.index(n)] = v
        if len(self.principal_point_names) == 2:
            p[self.index(self.principal_point_names[0])] = width / 2.0
            p[self.index(self.principal_point_names[1])] = height / 2.0
        return p

    def check_params(self, params) -> None:
        """ValueError naming the model and expected parameter names on a wrong last dimension."""
        shape = np.shape(params)
        if len(shape) == 0 or shape[-1] != self.num_params:
            raise ValueError(
                f"Camera model {self.name!r} expects {self.num_params} parameters "
                f"{list(self.param_names)} (last axis), got shape {tuple(shape)}."
            )

    def __hash__(self) -> int:
        return hash(self.name)

    def __eq__(self, other) -> bool:
        return isinstance(other, CameraModel) and other.name == self.name


def register_model(model: CameraModel) -> CameraModel:
    """Add `model` to the registry; registering a name twice is an error."""
    if model.name in _REGISTRY:
        raise ValueError(f"Camera model {model.name!r} is already registered.")
    _REGISTRY[model.name] = model
    return model


def get_model(name: "str | CameraModel") -> CameraModel:
    """The registered model called `name` (a CameraModel passes through)."""
    if isinstance(name, CameraModel):
        return name
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"Unknown camera model {name!r}; registered models are {sorted(_REGISTRY)}."
        ) from None


def list_models() -> list[CameraModel]:
    """All registered models, sorted by name."""
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]
