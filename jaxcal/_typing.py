"""Dimension names and array aliases used across jaxcal.

Dimensions: n_img (images/poses), n_pt (3D points), n_obs (observations),
n_cam (intrinsic groups), num_params (a model's parameter count), *batch (any leading dims).
"""

from jaxtyping import Array, Float, Int, Bool  # noqa: F401

PointsCam = Float[Array, "*batch 3"]
PointsWorld = Float[Array, "*batch 3"]
Pixels = Float[Array, "*batch 2"]
NormalizedXY = Float[Array, "*batch 2"]
Params = Float[Array, "*batch num_params"]
