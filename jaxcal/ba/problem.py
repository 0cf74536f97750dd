"""BundleProblem: the data of a bundle adjustment (host-side numpy, struct of arrays).

Conventions
* One camera model per problem (`model`, a registry name); `intrinsics[c]` is the parameter
  vector of intrinsic group c in the model's order; `image_camera[i]` is image i's group.
* Poses are cam_from_world: p_cam = R(quat_wxyz[i]) p_world + translation[i].
* Observations are a struct of arrays: observation k is point `obs_point[k]` seen in image
  `obs_image[k]` at pixel `obs_pixels[k]` with isotropic standard deviation `obs_sigma_px[k]`.
* Ground control points are tie points with a prior: point `gcp_point[g]` has surveyed XYZ
  `gcp_xyz[g]` with per-axis sigma `gcp_sigma[g]` (m). Check points never enter the adjustment:
  they are triangulated afterwards from `check_obs_*` and compared to `check_xyz`.
* Camera-position priors (GNSS/RTK): projection centre C_i = -R_i^T t_i ~ N(position_prior_xyz[i],
  diag(position_prior_sigma[i]^2)); rows with non-finite sigma carry no prior.
* Intrinsic priors: intrinsics[c] ~ N(intrinsic_prior_mean[c], intrinsic_prior_cov[c]) over the
  parameters that are free.
* World coordinates are local: `origin` (m) was subtracted on import and is added back on export.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import get_model


@dataclasses.dataclass(frozen=True, eq=False)
class BundleProblem:
    model: str
    intrinsics: np.ndarray  # (n_cam, num_params)
    image_camera: np.ndarray  # (n_img,) int
    quat_wxyz: np.ndarray  # (n_img, 4) cam_from_world
    translation: np.ndarray  # (n_img, 3) cam_from_world
    points: np.ndarray  # (n_pt, 3) world
    obs_pixels: np.ndarray  # (n_obs, 2)
    obs_image: np.ndarray  # (n_obs,) int
    obs_point: np.ndarray  # (n_obs,) int
    obs_sigma_px: np.ndarray | None = None  # (n_obs,), default 1 px
    # ground control (tie points with a position prior)
    gcp_point: np.ndarray | None = None  # (n_gcp,) int index into points
    gcp_xyz: np.ndarray | None = None  # (n_gcp, 3)
    gcp_sigma: np.ndarray | None = None  # (n_gcp, 3) m
    gcp_names: tuple[str, ...] | None = None
    # check points (evaluation only)
    check_xyz: np.ndarray | None = None  # (n_chk, 3)
    check_obs_pixels: np.ndarray | None = None  # (n_chk_obs, 2)
    check_obs_image: np.ndarray | None = None  # (n_chk_obs,)
    check_obs_point: np.ndarray | None = None  # (n_chk_obs,) index into check_xyz
    check_names: tuple[str, ...] | None = None
    # camera-position priors
    position_prior_xyz: np.ndarray | None = None  # (n_img, 3)
    position_prior_sigma: np.ndarray | None = None  # (n_img, 3) m, inf = none
    # intrinsic priors
    intrinsic_prior_mean: np.ndarray | None = None  # (n_cam, num_params)
    intrinsic_prior_cov: np.ndarray | None = None  # (n_cam, num_params, num_params)
    # bookkeeping (not used by the solver)
    image_names: tuple[str, ...] | None = None
    camera_sizes: np.ndarray | None = None  # (n_cam, 2) width, height px
    origin: np.ndarray | None = None  # (3,) local origin added back on export
    meta: dict = dataclasses.field(default_factory=dict)

    @property
    def num_cameras(self) -> int:
        return int(self.intrinsics.shape[0])

    @property
    def num_images(self) -> int:
        return int(self.quat_wxyz.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def num_observations(self) -> int:
        return int(self.obs_pixels.shape[0])

    def replace(self, **changes) -> "BundleProblem":
        return dataclasses.replace(self, **changes)

    def validate(self) -> None:
        """ValueError naming the field, index and fix for inconsistent shapes or indices."""
        model = get_model(self.model)
        n_cam, n_img, n_pt, n_obs = (self.num_cameras, self.num_images, self.num_points,
                                     self.num_observations)
        if n_img == 0 or n_pt == 0 or n_obs == 0:
            raise ValueError(f"BundleProblem is empty: {n_img} images, {n_pt} points, "
                             f"{n_obs} observations; nothing to adjust.")
        def shape(name, want):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"BundleProblem.{name} must have shape {want}, got {got}.")
        shape("intrinsics", (n_cam, model.num_params))
        shape("image_camera", (n_img,))
        shape("quat_wxyz", (n_img, 4))
        shape("translation", (n_img, 3))
        shape("points", (n_pt, 3))
        shape("obs_pixels", (n_obs, 2))
        shape("obs_image", (n_obs,))
        shape("obs_point", (n_obs,))
        if self.obs_sigma_px is not None:
            shape("obs_sigma_px", (n_obs,))
            if not np.all(np.asarray(self.obs_sigma_px) > 0):
                k = int(np.flatnonzero(~(np.asarray(self.obs_sigma_px) > 0))[0])
                raise ValueError(f"BundleProblem.obs_sigma_px[{k}] must be > 0, got {self.obs_sigma_px[k]}.")
        def index(name, n, what):
            a = np.asarray(getattr(self, name))
            bad = np.flatnonzero((a < 0) | (a >= n))
            if bad.size:
                k = int(bad[0])
                raise ValueError(f"BundleProblem.{name}[{k}] = {a[k]} is out of range: there are "
                                 f"{n} {what} (valid 0..{n - 1}); {bad.size} such entries.")
        index("image_camera", n_cam, "intrinsic groups")
        index("obs_image", n_img, "images")
        index("obs_point", n_pt, "points")
        for name in ("intrinsics", "quat_wxyz", "translation", "points", "obs_pixels"):
            a = np.asarray(getattr(self, name))
            if not np.all(np.isfinite(a)):
                k = np.argwhere(~np.isfinite(a))[0]
                raise ValueError(f"BundleProblem.{name}{list(k)} is not finite ({a[tuple(k)]}); "
                                 f"fix or drop that entry before solving.")
        if self.gcp_point is not None:
            n_gcp = len(self.gcp_point)
            shape("gcp_xyz", (n_gcp, 3))
            shape("gcp_sigma", (n_gcp, 3))
            index("gcp_point", n_pt, "points")
        if self.check_xyz is not None:
            n_chk = len(self.check_xyz)
            index("check_obs_image", n_img, "images")
            index("check_obs_point", n_chk, "check points")
        if self.position_prior_xyz is not None:
            shape("position_prior_xyz", (n_img, 3))
            shape("position_prior_sigma", (n_img, 3))
        if self.intrinsic_prior_mean is not None:
            shape("intrinsic_prior_mean", (n_cam, model.num_params))
            shape("intrinsic_prior_cov", (n_cam, model.num_params, model.num_params))
