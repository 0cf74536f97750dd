"""BundleProblem: the data of a bundle adjustment (host-side numpy, struct of arrays).

Conventions
* One camera model per problem (`model`, a registry name); `intrinsics[c]` is the parameter
  vector of intrinsic group c in the model's order; `image_camera[i]` is image i's group.
* Poses are cam_from_world: p_cam = R(quat_wxyz[i]) p_world + translation[i].
* Observations are a struct of arrays: observation k is point `obs_point[k]` seen in image
  `obs_image[k]` at pixel `obs_pixels[k]` with isotropic standard deviation `obs_sigma_px[k]`
  (inf: the observation carries no information, e.g. a held-out view; it is left out of the
  cost and the RMS). `obs_robust[k]` False keeps observation k outside SolveOptions' robust
  loss (control-point markers: a blunder there is found by a test, not silently down-weighted).
* Ground control points are tie points with a prior: point `gcp_point[g]` has surveyed XYZ
  `gcp_xyz[g]` with per-axis sigma `gcp_sigma[g]` (m). Check points never enter the adjustment:
  they are triangulated afterwards from `check_obs_*` and compared to `check_xyz`.
* Camera-position priors (GNSS/RTK): projection centre C_i = -R_i^T t_i ~ N(position_prior_xyz[i],
  diag(position_prior_sigma[i]^2)); rows with non-finite sigma carry no prior.
* Intrinsic priors: intrinsics[c] ~ N(intrinsic_prior_mean[c], intrinsic_prior_cov[c]) over the
  parameters that are free; a parameter with infinite prior variance has no prior.
* World coordinates are local: `origin` (m) was subtracted on import and is added back on export.

`BundleProblem` is the constructor from arrays (what readers and scripts build); its typed
parts are equinox pytrees with explicit shapes and units: `problem.cameras` (`Cameras`),
`problem.images` (`Images`, poses as `Rigid3` cam_from_world), `problem.observations`
(`Observations`), `problem.control` (`Control`: GCPs, camera-position and intrinsic priors)
and `problem.check_points` (`CheckPoints`, evaluation only); `BundleProblem.from_parts(...)`
assembles a problem from them.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float, Int

from ..camera import get_model
from ..geometry.rigid import Rigid3
from .blocks import validate_pose_ranges
from .rig_layout import RigLayout


class Cameras(eqx.Module):
    """Intrinsic groups: one registered model, params (n_cam, num_params) in its order."""

    model: str = eqx.field(static=True)
    params: Float[Array, "n_cam num_params"]
    sizes_px: Int[Array, "n_cam 2"] | None = None  # width, height


class Images(eqx.Module):
    """Images: pose cam_from_world (batched Rigid3: quat_wxyz (n_img, 4), translation m) and
    the intrinsic group each image uses."""

    cam_from_world: Rigid3
    camera_idx: Int[Array, " n_img"]
    names: tuple[str, ...] | None = eqx.field(static=True, default=None)


class Observations(eqx.Module):
    """Point point_idx[k] seen in image image_idx[k] at pixels[k] (px), isotropic sigma_px."""

    pixels: Float[Array, "n_obs 2"]
    image_idx: Int[Array, " n_obs"]
    point_idx: Int[Array, " n_obs"]
    sigma_px: Float[Array, " n_obs"]


class GroundControl(eqx.Module):
    """GCPs: tie point point_idx[g] has surveyed xyz[g] (m, local frame), sigma_m[g] per axis."""

    point_idx: Int[Array, " n_gcp"]
    xyz: Float[Array, "n_gcp 3"]
    sigma_m: Float[Array, "n_gcp 3"]
    names: tuple[str, ...] | None = eqx.field(static=True, default=None)


class PositionPriors(eqx.Module):
    """GNSS/RTK: image i's projection centre ~ N(xyz[i], diag(sigma_m[i]^2)); inf = none."""

    xyz: Float[Array, "n_img 3"]
    sigma_m: Float[Array, "n_img 3"]


class IntrinsicPriors(eqx.Module):
    """Group g's intrinsics ~ N(mean[g], cov[g]) over the parameters that are free."""

    mean: Float[Array, "n_cam num_params"]
    cov: Float[Array, "n_cam num_params num_params"]


class Control(eqx.Module):
    """What ties the block to the world or to prior knowledge (each part optional)."""

    gcps: GroundControl | None = None
    positions: PositionPriors | None = None
    intrinsics: IntrinsicPriors | None = None


class CheckPoints(eqx.Module):
    """Surveyed points that never enter the adjustment: triangulated afterwards from their
    image observations and compared with xyz (m)."""

    xyz: Float[Array, "n_chk 3"]
    pixels: Float[Array, "n_chk_obs 2"]
    image_idx: Int[Array, " n_chk_obs"]
    point_idx: Int[Array, " n_chk_obs"]  # index into xyz
    names: tuple[str, ...] | None = eqx.field(static=True, default=None)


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
    # (n_obs,) bool: False keeps an observation outside the robust loss (None: all inside)
    obs_robust: np.ndarray | None = None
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
    # camera rig: per-image poses composed of sensor and frame poses (jaxcal.model.rig_layout)
    rig: RigLayout | None = None
    # names of the pose rows as parameter blocks ((name, count), ... in row order; None: all
    # "image"), for pose blocks that are not images, e.g. a hand-eye X (jaxcal.model.blocks)
    pose_blocks: tuple[tuple[str, int], ...] | None = None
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

    def solve_pose_ranges(self) -> tuple[tuple[str, int], ...]:
        """The solve's pose blocks as (name, count) ranges: a rig's sensors and frames, else
        `pose_blocks`, else every pose row an "image"."""
        if self.rig is not None:
            return (("sensor", self.rig.num_sensors), ("frame", self.rig.num_frames))
        if self.pose_blocks is not None:
            return tuple((str(n), int(c)) for n, c in self.pose_blocks)
        return (("image", self.num_images),)

    def pose_index(self, name: str, i: int = 0) -> int:
        """The solve's pose row of block i of the range `name` (`solve_pose_ranges`): the
        index a term's `Blocks.poses` or `pose_cols` takes."""
        row = 0
        for n, c in self.solve_pose_ranges():
            if n == name:
                if not 0 <= i < c:
                    raise IndexError(f"pose block range {name!r} has {c} blocks; asked for {i}.")
                return row + i
            row += c
        raise KeyError(f"no pose block range {name!r}; the problem has "
                       f"{[n for n, _ in self.solve_pose_ranges()]}.")

    # ---- typed parts (numpy leaves; see the module docstring) ----

    @property
    def cameras(self) -> Cameras:
        return Cameras(self.model, np.asarray(self.intrinsics, np.float64),
                       None if self.camera_sizes is None else np.asarray(self.camera_sizes))

    @property
    def images(self) -> Images:
        return Images(Rigid3(np.asarray(self.quat_wxyz, np.float64),
                             np.asarray(self.translation, np.float64)),
                      np.asarray(self.image_camera), self.image_names)

    @property
    def observations(self) -> Observations:
        sigma = (np.ones(self.num_observations) if self.obs_sigma_px is None
                 else np.asarray(self.obs_sigma_px, np.float64))
        return Observations(np.asarray(self.obs_pixels, np.float64), np.asarray(self.obs_image),
                            np.asarray(self.obs_point), sigma)

    @property
    def control(self) -> Control:
        gcps = positions = intrinsics = None
        if self.gcp_point is not None and len(self.gcp_point):
            gcps = GroundControl(np.asarray(self.gcp_point), np.asarray(self.gcp_xyz, np.float64),
                                 np.asarray(self.gcp_sigma, np.float64), self.gcp_names)
        if self.position_prior_xyz is not None:
            positions = PositionPriors(np.asarray(self.position_prior_xyz, np.float64),
                                       np.asarray(self.position_prior_sigma, np.float64))
        if self.intrinsic_prior_mean is not None:
            intrinsics = IntrinsicPriors(np.asarray(self.intrinsic_prior_mean, np.float64),
                                         np.asarray(self.intrinsic_prior_cov, np.float64))
        return Control(gcps, positions, intrinsics)

    @property
    def check_points(self) -> CheckPoints | None:
        if self.check_xyz is None:
            return None
        return CheckPoints(np.asarray(self.check_xyz, np.float64),
                           np.asarray(self.check_obs_pixels, np.float64),
                           np.asarray(self.check_obs_image), np.asarray(self.check_obs_point),
                           self.check_names)

    @classmethod
    def from_parts(cls, cameras: Cameras, images: Images, points, observations: Observations,
                   control: Control | None = None, check_points: CheckPoints | None = None,
                   origin=None, meta: dict | None = None) -> "BundleProblem":
        """A problem from its typed parts (the inverse of the properties above)."""
        c = control or Control()
        g, p, ip, ck = c.gcps, c.positions, c.intrinsics, check_points
        f = lambda a: None if a is None else np.asarray(a)  # noqa: E731
        return cls(
            model=cameras.model, intrinsics=f(cameras.params), image_camera=f(images.camera_idx),
            quat_wxyz=f(images.cam_from_world.quat_wxyz),
            translation=f(images.cam_from_world.translation), points=f(points),
            obs_pixels=f(observations.pixels), obs_image=f(observations.image_idx),
            obs_point=f(observations.point_idx), obs_sigma_px=f(observations.sigma_px),
            gcp_point=None if g is None else f(g.point_idx), gcp_xyz=None if g is None else f(g.xyz),
            gcp_sigma=None if g is None else f(g.sigma_m), gcp_names=None if g is None else g.names,
            check_xyz=None if ck is None else f(ck.xyz),
            check_obs_pixels=None if ck is None else f(ck.pixels),
            check_obs_image=None if ck is None else f(ck.image_idx),
            check_obs_point=None if ck is None else f(ck.point_idx),
            check_names=None if ck is None else ck.names,
            position_prior_xyz=None if p is None else f(p.xyz),
            position_prior_sigma=None if p is None else f(p.sigma_m),
            intrinsic_prior_mean=None if ip is None else f(ip.mean),
            intrinsic_prior_cov=None if ip is None else f(ip.cov),
            image_names=images.names, camera_sizes=f(cameras.sizes_px), origin=f(origin),
            meta=dict(meta or {}))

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
        if self.obs_robust is not None:
            shape("obs_robust", (n_obs,))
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
        if self.pose_blocks is not None:
            if self.rig is not None:
                raise ValueError("BundleProblem: give pose_blocks or rig, not both (a rig's pose "
                                 "blocks are its sensors and frames).")
            validate_pose_ranges(self.pose_blocks, n_img)
        if self.rig is not None:
            self.rig.validate(n_img)
            q, t = self.rig.compose()
            dq = np.minimum(np.abs(q - self.quat_wxyz).max(1), np.abs(q + self.quat_wxyz).max(1))
            dt = np.abs(t - self.translation).max(1) / np.maximum(1.0, np.abs(t).max(1))
            bad = np.flatnonzero((dq > 1e-9) | (dt > 1e-9))
            if bad.size:
                raise ValueError(f"BundleProblem: image {int(bad[0])}'s pose is not its rig's "
                                 f"sensor_from_rig @ rig_from_world ({bad.size} such images); "
                                 "set quat_wxyz, translation = problem.rig.compose().")
