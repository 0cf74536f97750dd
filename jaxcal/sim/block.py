"""UAV block simulator: flight plans, true camera, tie points with visibility, noisy problems.

World frame: X east, Y north, Z up (m), block centred at the origin. Camera frame: x right,
y down, z forward (optical axis); poses are cam_from_world as in `jaxcal.ba.BundleProblem`.
A nadir camera flying along heading psi looks down (z_cam = -Z) with the top of the image
pointing forward (y_cam = -flight direction) and the long image side across track.

`simulate_block(design)` builds the noise-free geometry (`SimBlock`, the truth);
`make_problem(block, ...)` draws measurement noise, outliers, GCP survey noise and
camera-position priors and returns a `BundleProblem` ready for `jaxcal.ba.solve`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .control import check_grid, gcp_layout, position_prior_sigma
from .terrain import Terrain


# ----------------------------------------------------------------------------- camera


@dataclasses.dataclass(frozen=True)
class CameraSpec:
    """The true UAV camera. Defaults resemble a 20 MP 1-inch camera (5472 x 3648 px, 8.8 mm
    lens, 13.2 mm sensor width -> f = 3648 px, GSD 2.7 cm at 100 m) with a moderately
    distorted lens (about 50 px of radial distortion in the corners).

    Distortion is in the forward convention on normalised image coordinates (OpenCV/COLMAP):
    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + tangential(p1, p2). `cx_offset_px`,
    `cy_offset_px` move the principal point from the image centre.
    model: a registered model holding these parameters ("FULL_OPENCV": k4..k6 stay 0,
        "OPENCV": needs k3 = 0).
    """

    width_px: int = 5472
    height_px: int = 3648
    focal_mm: float = 8.8
    sensor_width_mm: float = 13.2
    k1: float = -0.02
    k2: float = 0.015
    k3: float = -0.005
    p1: float = 0.0005
    p2: float = -0.0003
    cx_offset_px: float = 12.0
    cy_offset_px: float = -8.0
    model: str = "FULL_OPENCV"

    @property
    def focal_px(self) -> float:
        return self.focal_mm / self.sensor_width_mm * self.width_px

    @property
    def pixel_pitch_mm(self) -> float:
        return self.sensor_width_mm / self.width_px

    def values(self) -> dict[str, float]:
        """Named parameter values (focal as both f and fx/fy)."""
        f = self.focal_px
        return {"f": f, "fx": f, "fy": f, "cx": self.width_px / 2 + self.cx_offset_px,
                "cy": self.height_px / 2 + self.cy_offset_px, "k1": self.k1, "k2": self.k2,
                "k3": self.k3, "p1": self.p1, "p2": self.p2}

    def params(self) -> np.ndarray:
        """The true parameter vector in the model's order."""
        from ..camera import get_model

        model = get_model(self.model)
        vals = self.values()
        if self.model == "METASHAPE_FRAME":  # offsets from the centre, p1/p2 swapped
            vals.update(cx=self.cx_offset_px, cy=self.cy_offset_px, p1=self.p2, p2=self.p1,
                        width=float(self.width_px), height=float(self.height_px))
        p = np.zeros(model.num_params)
        for i, name in enumerate(model.param_names):
            p[i] = vals.get(name, 0.0)
        missing = [n for n in ("k1", "k2", "k3", "p1", "p2")
                   if vals[n] != 0.0 and n not in model.param_names]
        if missing:
            raise ValueError(f"CameraSpec(model={self.model!r}) has no parameter(s) {missing}; "
                             f"set them to 0 or use model='FULL_OPENCV'.")
        return p

    def footprint_m(self, height_m: float) -> tuple[float, float]:
        """Nadir ground footprint (across-track, along-track) in m at `height_m` above ground."""
        return (height_m * self.width_px / self.focal_px, height_m * self.height_px / self.focal_px)


# ----------------------------------------------------------------------------- design


@dataclasses.dataclass(frozen=True)
class BlockDesign:
    """A UAV flight over a rectangular area (m), flight lines along `heading_deg` (from east).

    Geometry: width_m x length_m area (X x Y before the heading rotation), height_m above
    the terrain base, forward/side overlap fractions of the nadir footprint, snake pattern.
    Extras: `cross_strips` flight lines perpendicular to the main ones (evenly spaced),
    `double_grid` (a complete second grid at 90 deg), obliques (an extra image tilted by
    `oblique_tilt_deg` at every `oblique_every`-th station, tilt directions cycling forward,
    right, back, left), a second flying height (a full grid at `second_height_m`), a
    camera tilt for the whole flight (`tilt_deg`, forward pitch), position jitter (m) and
    attitude noise (deg) of the true poses.
    Tie points: `num_tie_points` candidates drawn uniformly over the covered ground, each
    seen in an image where it projects inside the frame (with `margin_px`) in front of the
    camera, and detected there with probability `detect_prob`; tracks shorter than
    `min_track` are dropped. GCPs (`gcp_layout`, see control.gcp_layout) and check points
    (`check_per_side`^2 on a grid) are seen wherever visible.
    """

    width_m: float = 200.0
    length_m: float = 200.0
    height_m: float = 100.0
    forward_overlap: float = 0.75
    side_overlap: float = 0.6
    heading_deg: float = 0.0
    cross_strips: int = 0
    double_grid: bool = False
    oblique_every: int = 0
    oblique_tilt_deg: float = 30.0
    second_height_m: float | None = None
    tilt_deg: float = 0.0
    jitter_position_m: float = 0.0
    jitter_attitude_deg: float = 0.0
    terrain: Terrain = Terrain()
    camera: CameraSpec = CameraSpec()
    num_tie_points: int = 1200
    detect_prob: float = 0.8
    min_track: int = 3
    margin_px: float = 10.0
    coverage_margin: float = 0.25
    gcp_layout: str = "corners"
    gcp_n: int = 9
    gcp_inset_m: float = 5.0
    check_per_side: int = 6
    seed: int = 0

    def __post_init__(self):
        for name in ("width_m", "length_m", "height_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BlockDesign({name}=...) must be positive, got {getattr(self, name)}.")
        for name in ("forward_overlap", "side_overlap"):
            v = getattr(self, name)
            if not 0 <= v < 0.95:
                raise ValueError(f"BlockDesign({name}=...) must be in [0, 0.95), got {v}.")
        if not 0 < self.detect_prob <= 1:
            raise ValueError(f"BlockDesign(detect_prob=...) must be in (0, 1], got {self.detect_prob}.")
        if self.oblique_every < 0 or self.cross_strips < 0:
            raise ValueError("BlockDesign(oblique_every=..., cross_strips=...) must be >= 0.")
        if not 0 <= self.oblique_tilt_deg < 60:
            raise ValueError(f"BlockDesign(oblique_tilt_deg=...) must be in [0, 60), got {self.oblique_tilt_deg}.")
        if self.min_track < 2:
            raise ValueError(f"BlockDesign(min_track=...) must be >= 2, got {self.min_track}.")

    def replace(self, **changes) -> "BlockDesign":
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------- truth


@dataclasses.dataclass(frozen=True, eq=False)
class SimBlock:
    """The noise-free simulated block (truth). Arrays are numpy float64.

    Images: quat_wxyz, translation (cam_from_world), centers (world), image_group ("nadir",
    "oblique", "cross", "high"). Points: points (n_pt, 3) true tie points incl. GCPs
    (`gcp_point`) and one twin tie point at each check point (`check_twin_point`, used for
    posterior sigma). Check points: check_xyz (n_chk, 3) with their own observations.
    Observations are noise-free pixels.
    """

    design: BlockDesign
    model: str
    intrinsics: np.ndarray
    quat_wxyz: np.ndarray
    translation: np.ndarray
    centers: np.ndarray
    image_group: tuple[str, ...]
    points: np.ndarray
    obs_image: np.ndarray
    obs_point: np.ndarray
    obs_pixels: np.ndarray
    gcp_point: np.ndarray
    gcp_names: tuple[str, ...]
    check_xyz: np.ndarray
    check_twin_point: np.ndarray
    check_obs_image: np.ndarray
    check_obs_point: np.ndarray
    check_obs_pixels: np.ndarray
    footprints: np.ndarray  # (n_img, 4, 2) ground corners of each image (pinhole approx.)

    @property
    def num_images(self) -> int:
        return len(self.quat_wxyz)

    @property
    def num_points(self) -> int:
        return len(self.points)

    @property
    def num_observations(self) -> int:
        return len(self.obs_image)

    @property
    def gcp_xyz(self) -> np.ndarray:
        return self.points[self.gcp_point]

    def summary(self) -> str:
        groups = {g: self.image_group.count(g) for g in dict.fromkeys(self.image_group)}
        g = ", ".join(f"{v} {k}" for k, v in groups.items())
        return (f"{self.num_images} images ({g}), {self.num_points} points, "
                f"{self.num_observations} observations, {len(self.gcp_point)} GCPs, "
                f"{len(self.check_xyz)} check points")


def _rodrigues(axis_angle) -> np.ndarray:
    w = np.asarray(axis_angle, float)
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def nadir_world_from_cam(heading_rad: float) -> np.ndarray:
    """World-from-camera rotation of a nadir camera flying along `heading_rad` (from east):
    z_cam down, y_cam = -flight direction (image top forward), x_cam = right of the flight."""
    d = np.array([np.cos(heading_rad), np.sin(heading_rad), 0.0])
    y_c = -d
    z_c = np.array([0.0, 0.0, -1.0])
    x_c = np.cross(y_c, z_c)
    return np.column_stack([x_c, y_c, z_c])


def tilt_in_camera(tilt_rad: float, direction_rad: float) -> np.ndarray:
    """Camera-frame rotation tilting the optical axis by `tilt_rad` towards `direction_rad`
    (0 = forward = -y_cam, pi/2 = right = +x_cam)."""
    u = np.array([np.sin(direction_rad), -np.cos(direction_rad), 0.0])
    axis = np.cross([0.0, 0.0, 1.0], u)
    return _rodrigues(axis * tilt_rad)


def _grid_stations(width, length, height, spacing_along, spacing_across, heading_rad,
                   z_base):
    """Snake-pattern stations (centres, headings) covering width (along) x length (across)."""
    n_lines = max(1, int(np.ceil(length / spacing_across - 1e-9)) + 1)
    n_st = max(2, int(np.ceil(width / spacing_along - 1e-9)) + 1)
    across = np.linspace(-length / 2, length / 2, n_lines) if n_lines > 1 else np.zeros(1)
    along = np.linspace(-width / 2, width / 2, n_st)
    d = np.array([np.cos(heading_rad), np.sin(heading_rad)])
    n = np.array([-d[1], d[0]])
    centres, headings = [], []
    for j, a in enumerate(across):
        xs = along if j % 2 == 0 else along[::-1]
        h = heading_rad if j % 2 == 0 else heading_rad + np.pi
        for s in xs:
            xy = s * d + a * n
            centres.append([xy[0], xy[1], z_base + height])
            headings.append(h)
    return np.array(centres), np.array(headings)


def flight_plan(design: BlockDesign) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """True camera stations: centres (n, 3), world_from_cam rotations (n, 3, 3), groups."""
    cam = design.camera
    rng = np.random.default_rng([design.seed, 1])
    psi = np.deg2rad(design.heading_deg)
    z0 = design.terrain.base_m
    centres, rots, groups = [], [], []
    tilt = tilt_in_camera(np.deg2rad(design.tilt_deg), 0.0)

    def add(cs, hs, group, h):
        for c, hd in zip(cs, hs):
            centres.append(c)
            rots.append(nadir_world_from_cam(hd) @ tilt)
            groups.append(group)

    def grid(h, heading, group, width, length):
        fp_across, fp_along = cam.footprint_m(h)
        return _grid_stations(width, length, h, (1 - design.forward_overlap) * fp_along,
                              (1 - design.side_overlap) * fp_across, heading, z0)

    main_c, main_h = grid(design.height_m, psi, "nadir", design.width_m, design.length_m)
    add(main_c, main_h, "nadir", design.height_m)
    if design.oblique_every > 0:
        t = np.deg2rad(design.oblique_tilt_deg)
        for k, i in enumerate(range(0, len(main_c), design.oblique_every)):
            alpha = (k % 4) * np.pi / 2
            centres.append(main_c[i])
            rots.append(nadir_world_from_cam(main_h[i]) @ tilt_in_camera(t, alpha))
            groups.append("oblique")
    if design.double_grid:
        c, h = grid(design.height_m, psi + np.pi / 2, "cross", design.length_m, design.width_m)
        add(c, h, "cross", design.height_m)
    elif design.cross_strips > 0:
        fp_across, fp_along = cam.footprint_m(design.height_m)
        c, h = _grid_stations(design.length_m, 0.0, design.height_m,
                              (1 - design.forward_overlap) * fp_along, 1.0, psi + np.pi / 2, z0)
        n_st = len(c)
        offsets = (np.linspace(-design.width_m / 2, design.width_m / 2, design.cross_strips + 2)[1:-1]
                   if design.cross_strips > 1 else np.zeros(1))
        d = np.array([np.cos(psi), np.sin(psi)])
        for j, off in enumerate(offsets):
            cc = c.copy()
            cc[:, :2] += off * d
            hh = h if j % 2 == 0 else h + np.pi
            cc = cc if j % 2 == 0 else cc[::-1]
            add(cc, hh[:n_st], "cross", design.height_m)
    if design.second_height_m is not None:
        c, h = grid(design.second_height_m, psi, "high", design.width_m, design.length_m)
        add(c, h, "high", design.second_height_m)
    centres = np.array(centres, float)
    rots = np.array(rots, float)
    if design.jitter_position_m > 0:
        centres = centres + rng.normal(0, design.jitter_position_m, centres.shape)
    if design.jitter_attitude_deg > 0:
        noise = rng.normal(0, np.deg2rad(design.jitter_attitude_deg), (len(rots), 3))
        rots = np.array([R @ _rodrigues(w) for R, w in zip(rots, noise)])
    return centres, rots, groups


def _project(model, params, R_cw, t_cw, X):
    """Pixels (n_img, n_pt, 2), valid (n_img, n_pt), depth (n_img, n_pt) of world points."""
    import jax.numpy as jnp

    from ..camera import img_from_cam

    pc = np.einsum("iab,pb->ipa", R_cw, X) + t_cw[:, None, :]
    uv, valid = img_from_cam(model, jnp.asarray(params), jnp.asarray(pc))
    return np.asarray(uv), np.asarray(valid), pc[..., 2]


def in_frame(cam: "CameraSpec", uv, valid, depth, X_cam_xy_over_z=None, margin_px: float = 0.0):
    """Inside the image (with margin), in front of the camera and within the lens' field of
    view: the undistorted ray must lie within 1.15 x the frame's half-diagonal, since a
    polynomial distortion folds far off-axis points back into the frame."""
    ok = ((uv[..., 0] >= margin_px) & (uv[..., 0] <= cam.width_px - margin_px)
          & (uv[..., 1] >= margin_px) & (uv[..., 1] <= cam.height_px - margin_px) & valid & (depth > 0))
    if X_cam_xy_over_z is not None:
        r_max = 0.5 * np.hypot(cam.width_px, cam.height_px) / cam.focal_px
        ok &= np.hypot(X_cam_xy_over_z[..., 0], X_cam_xy_over_z[..., 1]) <= 1.15 * r_max
    return ok


def _normalized(R_cw, t_cw, X):
    pc = np.einsum("iab,pb->ipa", R_cw, X) + t_cw[:, None, :]
    z = np.where(np.abs(pc[..., 2]) > 1e-9, pc[..., 2], 1e-9)
    return pc[..., :2] / z[..., None]


def _footprints(cam: CameraSpec, R_wc, centres, z_ground) -> np.ndarray:
    """Ground corners (n, 4, 2) of each image by intersecting pinhole corner rays with z_ground
    (distortion ignored: a plotting aid)."""
    f, cx, cy = cam.focal_px, params_value(cam, "cx"), params_value(cam, "cy")
    W, H = cam.width_px, cam.height_px
    corners = np.array([[0, 0], [W, 0], [W, H], [0, H]], float)
    rays_c = np.column_stack([(corners[:, 0] - cx) / f, (corners[:, 1] - cy) / f, np.ones(4)])
    out = np.zeros((len(centres), 4, 2))
    for i, (R, C) in enumerate(zip(R_wc, centres)):
        r = rays_c @ R.T
        s = (z_ground - C[2]) / np.minimum(r[:, 2], -1e-3)
        out[i] = C[:2] + s[:, None] * r[:, :2]
    return out


def params_value(cam: CameraSpec, name: str) -> float:
    """A named true camera value (f, cx, cy, k1, ...)."""
    return cam.values()[name]


def simulate_block(design: BlockDesign = BlockDesign()) -> SimBlock:
    """Noise-free block geometry (the truth) for `design`. See `BlockDesign`.

    Raises ValueError when a GCP or check point is seen in fewer than 2 images.
    """
    from ..runtime.x64 import require_x64
    from ..geometry import so3_np

    require_x64()
    cam = design.camera
    params = cam.params()
    rng = np.random.default_rng([design.seed, 2])
    centres, R_wc, groups = flight_plan(design)
    R_cw = np.transpose(R_wc, (0, 2, 1))
    t_cw = -np.einsum("iab,ib->ia", R_cw, centres)

    # candidate tie points over the covered ground
    fp_across, fp_along = cam.footprint_m(design.height_m)
    mx = design.coverage_margin * fp_along
    my = design.coverage_margin * fp_across
    half = np.array([design.width_m / 2 + mx, design.length_m / 2 + my])
    xy = rng.uniform(-half, half, (design.num_tie_points, 2))
    c, s = np.cos(np.deg2rad(design.heading_deg)), np.sin(np.deg2rad(design.heading_deg))
    rot2 = np.array([[c, -s], [s, c]])
    xy = xy @ rot2.T
    tie = design.terrain.points(xy)
    gcp_xy = gcp_layout(design.gcp_layout, design.width_m, design.length_m, n=design.gcp_n,
                        inset_m=design.gcp_inset_m) @ rot2.T
    gcp = design.terrain.points(gcp_xy)
    chk_xy = check_grid(design.width_m, design.length_m, n_per_side=design.check_per_side) @ rot2.T
    chk = design.terrain.points(chk_xy)

    def visible(X):
        uv, valid, depth = _project(design.camera.model, params, R_cw, t_cw, X)
        return uv, in_frame(cam, uv, valid, depth, _normalized(R_cw, t_cw, X), design.margin_px)

    uv_t, vis_t = visible(tie)
    vis_t &= rng.uniform(size=vis_t.shape) < design.detect_prob
    keep_t = vis_t.sum(0) >= design.min_track
    uv_g, vis_g = visible(gcp)
    uv_c, vis_c = visible(chk)
    for name, vis, xyz in (("GCP", vis_g, gcp), ("check point", vis_c, chk)):
        bad = np.flatnonzero(vis.sum(0) < 2)
        if bad.size:
            raise ValueError(f"{name} {int(bad[0])} at {np.round(xyz[bad[0]], 1).tolist()} m is seen "
                             f"in {int(vis[:, bad[0]].sum())} image(s) (< 2); move it inside the "
                             f"block or reduce gcp_inset_m / the check grid.")

    # points: GCPs first, then check twins, then tie points
    points = np.vstack([gcp, chk, tie[keep_t]])
    uv_all = np.concatenate([uv_g, uv_c, uv_t[:, keep_t]], axis=1)
    vis_all = np.concatenate([vis_g, vis_c, vis_t[:, keep_t]], axis=1)
    img_idx, pt_idx = np.nonzero(vis_all)
    order = np.lexsort((img_idx, pt_idx))
    img_idx, pt_idx = img_idx[order], pt_idx[order]
    obs_px = uv_all[img_idx, pt_idx]
    ci, cp = np.nonzero(vis_c)
    order = np.lexsort((ci, cp))
    ci, cp = ci[order], cp[order]

    quat = so3_np.quat_from_matrix(R_cw)
    return SimBlock(
        design=design, model=cam.model, intrinsics=params, quat_wxyz=quat, translation=t_cw,
        centers=centres, image_group=tuple(groups), points=points,
        obs_image=img_idx.astype(np.int64), obs_point=pt_idx.astype(np.int64), obs_pixels=obs_px,
        gcp_point=np.arange(len(gcp), dtype=np.int64),
        gcp_names=tuple(f"GCP{k + 1}" for k in range(len(gcp))),
        check_xyz=chk, check_twin_point=np.arange(len(gcp), len(gcp) + len(chk), dtype=np.int64),
        check_obs_image=ci.astype(np.int64), check_obs_point=cp.astype(np.int64),
        check_obs_pixels=uv_c[ci, cp],
        footprints=_footprints(cam, R_wc, centres, design.terrain.base_m),
    )


# ----------------------------------------------------------------------------- noisy problem


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise and control accuracy for one adjustment.

    sigma_px: image measurement noise (px, isotropic Gaussian) of tie, GCP and check points.
    outlier_fraction / outlier_px: fraction of tie observations replaced by gross errors,
        uniform in +-outlier_px (excluding the inner third) per axis.
    gcp_sigma_m: survey sigma (x, y, z) of GCPs (m): both the noise drawn and the prior weight.
    position_sigma_m: camera-position prior sigma (m, horizontal; vertical x1.5), None = none
        (RTK ~0.025, standalone GNSS ~3).
    """

    sigma_px: float = 0.5
    outlier_fraction: float = 0.0
    outlier_px: float = 30.0
    gcp_sigma_m: tuple[float, float, float] = (0.01, 0.01, 0.02)
    position_sigma_m: float | None = None


def draw_noise(block: SimBlock, noise: NoiseSpec, seed) -> dict[str, np.ndarray]:
    """One realisation of every random error for `block` (pixels, GCP and position errors)."""
    rng = np.random.default_rng(seed)
    n_obs, n_chk = block.num_observations, len(block.check_obs_image)
    d_obs = rng.normal(0, noise.sigma_px, (n_obs, 2))
    if noise.outlier_fraction > 0:
        is_gcp_or_chk = block.obs_point < len(block.gcp_point) + len(block.check_xyz)
        cand = np.flatnonzero(~is_gcp_or_chk)
        k = int(round(noise.outlier_fraction * len(cand)))
        idx = rng.choice(cand, size=k, replace=False)
        mag = rng.uniform(noise.outlier_px / 3, noise.outlier_px, (k, 2))
        d_obs[idx] = mag * rng.choice([-1.0, 1.0], size=(k, 2))
    sig_pos = position_prior_sigma(block.num_images, noise.position_sigma_m)
    d_pos = rng.normal(0, 1, (block.num_images, 3)) * np.where(np.isfinite(sig_pos), sig_pos, 0.0)
    return {
        "obs": d_obs,
        "check_obs": rng.normal(0, noise.sigma_px, (n_chk, 2)),
        "gcp": rng.normal(0, 1, (len(block.gcp_point), 3)) * np.asarray(noise.gcp_sigma_m),
        "position": d_pos,
    }


def make_problem(block: SimBlock, noise: NoiseSpec = NoiseSpec(), *, seed=0,
                 draws: dict | None = None, intrinsics: np.ndarray | None = None,
                 intrinsic_prior: tuple[np.ndarray, np.ndarray] | None = None,
                 gcp: bool = True, perturb_init: bool = True):
    """A noisy `BundleProblem` of `block`.

    intrinsics: initial (or, when held fixed, assumed) parameter vector; default the truth.
    intrinsic_prior: (mean (P,), cov (P, P)) prior on the intrinsics (pre-calibration).
    gcp: include the GCP priors (False: the GCPs stay plain tie points).
    draws: a `draw_noise` result (for Monte Carlo); else drawn from `seed`.
    perturb_init: start poses/points slightly off the truth (5 cm, 0.01 deg) so the solve has work.
    Truth stays in `block`; `problem.meta["sim"]` records the block summary.
    """
    from ..model import BundleProblem

    d = draws if draws is not None else draw_noise(block, noise, seed)
    rng = np.random.default_rng([int(np.sum(np.abs(d["obs"][:3])) * 1e6) % (2**31), 7])
    quat, trans, pts = block.quat_wxyz.copy(), block.translation.copy(), block.points.copy()
    if perturb_init:
        pts = pts + rng.normal(0, 0.05, pts.shape)
        trans = trans + rng.normal(0, 0.05, trans.shape)
    intr = np.asarray(block.intrinsics if intrinsics is None else intrinsics, float)[None, :].copy()
    sig_pos = position_prior_sigma(block.num_images, noise.position_sigma_m)
    has_pos = noise.position_sigma_m is not None
    has_gcp = gcp and len(block.gcp_point) > 0
    n_obs = block.num_observations
    kw = {}
    if intrinsic_prior is not None:
        mean, cov = intrinsic_prior
        kw = dict(intrinsic_prior_mean=np.asarray(mean, float)[None], intrinsic_prior_cov=np.asarray(cov, float)[None])
    return BundleProblem(
        model=block.model, intrinsics=intr, image_camera=np.zeros(block.num_images, np.int64),
        quat_wxyz=quat, translation=trans, points=pts,
        obs_pixels=block.obs_pixels + d["obs"], obs_image=block.obs_image, obs_point=block.obs_point,
        obs_sigma_px=np.full(n_obs, noise.sigma_px),
        gcp_point=block.gcp_point if has_gcp else None,
        gcp_xyz=(block.gcp_xyz + d["gcp"]) if has_gcp else None,
        gcp_sigma=np.tile(np.asarray(noise.gcp_sigma_m, float), (len(block.gcp_point), 1)) if has_gcp else None,
        gcp_names=block.gcp_names if has_gcp else None,
        check_xyz=block.check_xyz, check_obs_pixels=block.check_obs_pixels + d["check_obs"],
        check_obs_image=block.check_obs_image, check_obs_point=block.check_obs_point,
        check_names=tuple(f"CHK{k + 1}" for k in range(len(block.check_xyz))),
        # no GNSS: a prior of infinite sigma (no information, exactly no prior), so blocks
        # with and without camera positions share one compiled solve
        position_prior_xyz=(block.centers + d["position"]) if has_pos else block.centers.copy(),
        position_prior_sigma=sig_pos,
        image_names=tuple(f"img_{i:04d}_{g}.jpg" for i, g in enumerate(block.image_group)),
        camera_sizes=np.array([[block.design.camera.width_px, block.design.camera.height_px]]),
        origin=np.zeros(3), meta={"sim": block.summary()}, **kw,
    )
