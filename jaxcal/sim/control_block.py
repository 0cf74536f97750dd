"""A synthetic UAV block with ground control whose observation-group accuracies are known.

For Monte Carlo tests of variance-component estimation and data snooping (Baarda): every
observation group is drawn from a stated Gaussian, so an estimator can be checked against the
sigmas that made the data.

* Tie points: the true projections of `simulate_block` plus N(0, tie_sigma_px^2) per pixel
  coordinate, in a `BundleProblem` without control (obs_sigma_px None, i.e. 1 px a priori).
* Control points: `num_gcp` GCPs then `num_check` check points, well spread over the block
  (farthest-point order on a grid, so 9 + 4 give a 3 x 3 grid and the four cell centres), each
  seen in >= 3 images; marker pixels = true projection + N(0, marker_sigma_px^2) per
  coordinate (COLMAP pixel origin, the convention of the camera models); surveyed coordinates
  = truth + N(0, diag(sxy, sxy, sz)^2), in the block's local frame (crs None). They come back
  as `jaxcal.io.gcp.ControlPoints`, the input of `jaxcal.block.adjust.prepare_block`.
* Camera positions (GNSS), optional: true projection centres + N(0, diag(sxy, sxy, sz)^2) as
  the problem's position priors.
* One optional blunder in a marker observation or a surveyed coordinate, recorded.

The geometry (flight plan, tie points, control layout) depends only on the design, so every
seed gives problems of the same shapes (one compiled solve for a Monte Carlo run); `seed`
draws the noise, the initial-state perturbation and the intrinsics error, each from its own
stream, so adding a blunder leaves every other draw unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
import types
from collections.abc import Mapping

import numpy as np

from .block import BlockDesign, CameraSpec, _normalized, _project, in_frame, simulate_block
from .terrain import Terrain

#: camera, flight and terrain of the small block: 3 strips x 6 nadir images of a
#: 1500 x 1000 px RADIAL camera (f = 1000 px) at 60 m over undulating ground (the
#: relief separates focal length from flying height)
SMALL_DESIGN = BlockDesign(
    width_m=75.0, length_m=72.0, height_m=60.0, forward_overlap=0.75, side_overlap=0.6,
    terrain=Terrain(kind="undulating", amplitude_m=8.0, wavelength_m=120.0),
    camera=CameraSpec(width_px=1500, height_px=1000, focal_mm=8.8, sensor_width_mm=13.2,
                      k1=-0.02, k2=0.015, k3=0.0, p1=0.0, p2=0.0, cx_offset_px=4.0,
                      cy_offset_px=-3.0, model="RADIAL"),
    num_tie_points=450, gcp_layout="none", check_per_side=3, margin_px=10.0)

#: the same camera model at full size (5472 x 3648 px) over a 200 x 200 m block at 100 m
LARGE_DESIGN = BlockDesign(
    terrain=Terrain(kind="undulating", amplitude_m=6.0, wavelength_m=200.0),
    camera=CameraSpec(k3=0.0, p1=0.0, p2=0.0, model="RADIAL"),
    num_tie_points=3000, gcp_layout="none", check_per_side=3)

#: default error of the initial intrinsics: focal length relative sigma, principal point
#: sigma (px), relative sigma of each distortion coefficient
DEFAULT_INTRINSICS_ERROR = types.MappingProxyType(
    {"focal_rel": 0.005, "principal_point_px": 3.0, "distortion_rel": 0.2})

#: sigmas of the initial-state perturbation: projection centres and tie points (m), attitude (deg)
INIT_POSITION_SIGMA_M = 0.3
INIT_ATTITUDE_SIGMA_DEG = 0.1
INIT_POINT_SIGMA_M = 0.3

MIN_CONTROL_VIEWS = 3

_FOCAL = ("f", "fx", "fy", "c")
_PRINCIPAL = ("cx", "cy", "xp", "yp")
_NOT_ESTIMATED = ("width", "height")  # METASHAPE_FRAME carries the image size as parameters

# independent random streams of one seed (numpy SeedSequence keys)
_TIE, _MARKER, _SURVEY, _POSITION, _INIT, _INTRINSICS, _BLUNDER = range(7)


@dataclasses.dataclass(frozen=True, eq=False)
class ControlBlock:
    """A simulated block with ground control (module docstring).

    problem: `BundleProblem` of the tie points only (image_names, camera_sizes, initial state
        perturbed, obs_sigma_px None; position priors when GNSS was simulated).
    control: `ControlPoints` (local frame, crs None), GCPs first, check points last.
    truth: "model" (str), "intrinsics" (P,), "quat_wxyz" (n_img, 4) and "translation"
        (n_img, 3) cam_from_world, "centers" (n_img, 3) m, "points" (n_pt, 3) m (the tie points,
        in problem order), "obs_pixels" (n_obs, 2) the noise-free tie observations,
        "control_xyz" (n_ctrl, 3) m, "marker_pixels" (k, 2) the noise-free marker observations.
    blunder: None, or what was added where: kind "marker" -> point, name, obs (index among the
        point's observations), index (into control.obs_*), image, size_sigma, offset_px (2,);
        kind "gcp" -> point, name, axis, size_sigma, offset_m.
    sigmas: the group sigmas used: tie_px, marker_px, gcp_xy_m, gcp_z_m, position_xy_m,
        position_z_m (the last two None without GNSS).
    """

    problem: object
    control: object
    truth: dict
    blunder: dict | None
    sigmas: dict


def _spread_points(n: int, half: np.ndarray, grid: int = 25) -> np.ndarray:
    """n horizontal positions (n, 2) in [-half, half] in farthest-point order from a corner."""
    gx, gy = np.meshgrid(np.linspace(-half[0], half[0], grid), np.linspace(-half[1], half[1], grid))
    cand = np.column_stack([gx.ravel(), gy.ravel()])
    picked = [0]
    dist = np.linalg.norm(cand - cand[0], axis=1)
    while len(picked) < n:
        k = int(np.argmax(dist))
        picked.append(k)
        dist = np.minimum(dist, np.linalg.norm(cand - cand[k], axis=1))
    return cand[picked[:n]]


@functools.lru_cache(maxsize=8)
def _geometry(design: BlockDesign, n_ctrl: int) -> dict:
    """The noise-free block of `design` with n_ctrl control points (read-only arrays, cached:
    the geometry does not depend on the seed). Keys: model, intrinsics, quat_wxyz,
    translation, centers, image_group, tie_points, obs_image, obs_point, obs_pixels,
    control_xyz, views (n_ctrl,), marker_point, marker_image, marker_pixels (by point, image)."""
    from ..geometry import so3_np

    block = simulate_block(design)
    # tie points only: the simulator's own GCPs and check twins come first, drop them
    n_drop = len(block.gcp_point) + len(block.check_xyz)
    keep = block.obs_point >= n_drop
    half = np.array([design.width_m / 2, design.length_m / 2]) - design.gcp_inset_m
    if np.any(half <= 0):
        raise ValueError(f"BlockDesign(gcp_inset_m={design.gcp_inset_m}) leaves no area inside a "
                         f"{design.width_m} x {design.length_m} m block.")
    c, s = np.cos(np.deg2rad(design.heading_deg)), np.sin(np.deg2rad(design.heading_deg))
    xy = _spread_points(n_ctrl, half) @ np.array([[c, -s], [s, c]]).T
    ctrl_xyz = design.terrain.points(xy)
    R_cw = so3_np.matrix_from_quat(block.quat_wxyz)
    uv, valid, depth = _project(block.model, block.intrinsics, R_cw, block.translation, ctrl_xyz)
    seen = in_frame(design.camera, uv, valid, depth,
                    _normalized(R_cw, block.translation, ctrl_xyz), design.margin_px)
    m_point, m_image = (a.astype(np.int64) for a in np.nonzero(seen.T))  # by point, then image
    geo = dict(model=block.model, intrinsics=block.intrinsics, quat_wxyz=block.quat_wxyz,
               translation=block.translation, centers=block.centers, image_group=block.image_group,
               tie_points=block.points[n_drop:], obs_image=block.obs_image[keep],
               obs_point=block.obs_point[keep] - n_drop, obs_pixels=block.obs_pixels[keep],
               control_xyz=ctrl_xyz, views=seen.sum(0), marker_point=m_point, marker_image=m_image,
               marker_pixels=uv[m_image, m_point])
    for v in geo.values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    return geo


def _perturbed_intrinsics(model_name: str, params: np.ndarray, error: Mapping, rng) -> np.ndarray:
    """params with focal, principal point and distortion errors drawn from `error`."""
    from ..camera import get_model

    unknown = set(error) - set(DEFAULT_INTRINSICS_ERROR)
    if unknown:
        raise ValueError(f"make_control_block(intrinsics_error=...) has unknown keys {sorted(unknown)}; "
                         f"use {sorted(DEFAULT_INTRINSICS_ERROR)}.")
    e = {**{k: 0.0 for k in DEFAULT_INTRINSICS_ERROR}, **error}
    out = params.copy()
    z = rng.normal(size=len(params))
    for i, name in enumerate(get_model(model_name).param_names):
        if name in _FOCAL:
            out[i] = params[i] * (1 + e["focal_rel"] * z[i])
        elif name in _PRINCIPAL:
            out[i] = params[i] + e["principal_point_px"] * z[i]
        elif name not in _NOT_ESTIMATED:
            out[i] = params[i] * (1 + e["distortion_rel"] * z[i])
    return out


def _check_blunder(blunder: Mapping, num_points: int, views: np.ndarray) -> None:
    """ValueError naming the key when `blunder` does not describe one observation or point."""
    kind = blunder.get("kind")
    need = {"marker": ("kind", "point", "obs", "size_sigma"), "gcp": ("kind", "point", "axis", "size_sigma")}
    if kind not in need:
        raise ValueError(f"make_control_block(blunder={dict(blunder)!r}): 'kind' must be 'marker' or "
                         f"'gcp', got {kind!r}.")
    missing = [k for k in need[kind] if k not in blunder]
    extra = sorted(set(blunder) - set(need[kind]))
    if missing or extra:
        raise ValueError(f"make_control_block(blunder=...) of kind {kind!r} needs exactly the keys "
                         f"{list(need[kind])}; missing {missing}, unknown {extra}.")
    p = blunder["point"]
    if not 0 <= p < num_points:
        raise ValueError(f"make_control_block(blunder=...): point {p} is not in [0, {num_points}).")
    if kind == "marker" and not 0 <= blunder["obs"] < views[p]:
        raise ValueError(f"make_control_block(blunder=...): point {p} has {int(views[p])} "
                         f"observations, so obs must be in [0, {int(views[p])}), got {blunder['obs']}.")
    if kind == "gcp" and blunder["axis"] not in (0, 1, 2):
        raise ValueError(f"make_control_block(blunder=...): axis must be 0, 1 or 2, got {blunder['axis']}.")


def _check_arguments(seed, num_gcp: int, num_check: int, tie_sigma_px: float, marker_sigma_px: float,
                     gcp_sigma_xy_m: float, gcp_sigma_z_m: float, position_sigma_xy_m: float | None,
                     position_sigma_z_m: float | None) -> float | None:
    """ValueError naming the argument of `make_control_block` that is out of range; returns the
    GNSS height sigma (m), defaulted to 1.5 x the horizontal one (None without positions)."""
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"make_control_block(seed=...) must be a non-negative int, got {seed!r}.")
    if num_gcp < 0 or num_check < 0 or num_gcp + num_check == 0:
        raise ValueError(f"make_control_block(num_gcp={num_gcp}, num_check={num_check}) must be >= 0 "
                         f"with at least one control point.")
    for name, v in (("tie_sigma_px", tie_sigma_px), ("marker_sigma_px", marker_sigma_px),
                    ("gcp_sigma_xy_m", gcp_sigma_xy_m), ("gcp_sigma_z_m", gcp_sigma_z_m)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"make_control_block({name}=...) must be positive and finite, got {v}.")
    if position_sigma_xy_m is None and position_sigma_z_m is not None:
        raise ValueError("make_control_block(position_sigma_z_m=...) needs position_sigma_xy_m too.")
    if position_sigma_xy_m is not None:
        position_sigma_z_m = 1.5 * position_sigma_xy_m if position_sigma_z_m is None else position_sigma_z_m
        if not (position_sigma_xy_m > 0 and position_sigma_z_m > 0):
            raise ValueError(f"make_control_block(position_sigma_xy_m={position_sigma_xy_m}, "
                             f"position_sigma_z_m={position_sigma_z_m}) must be positive.")
    return position_sigma_z_m


def _apply_blunder(blunder: Mapping, views, names, image_names, m_point, m_image, marker_pixels,
                   surveyed, sigma_ctrl, marker_sigma_px: float, rng) -> dict:
    """Add the `blunder` (make_control_block's argument) to `marker_pixels` (px) or `surveyed`
    (m), both changed in place, drawing its direction or sign from `rng`; returns its record."""
    _check_blunder(blunder, len(names), views)
    p = int(blunder["point"])
    size = float(blunder["size_sigma"])
    if blunder["kind"] == "marker":
        j = int(blunder["obs"])
        k = int(np.flatnonzero(m_point == p)[j])
        a = rng.uniform(0, 2 * np.pi)
        offset = size * marker_sigma_px * np.array([np.cos(a), np.sin(a)])
        marker_pixels[k] += offset
        record = dict(kind="marker", point=p, name=names[p], obs=j, index=k,
                      image=image_names[m_image[k]], size_sigma=size, offset_px=offset)
    else:
        ax = int(blunder["axis"])
        offset = float(rng.choice([-1.0, 1.0]) * size * sigma_ctrl[p, ax])
        surveyed[p, ax] += offset
        record = dict(kind="gcp", point=p, name=names[p], axis=ax, size_sigma=size, offset_m=offset)
    return record


def _initial_state(geo: dict, intrinsics_error: Mapping | None, r, rng_intrinsics):
    """The adjustment's start: projection centres, attitudes and tie points drawn off the truth
    from `r`, intrinsics perturbed by `intrinsics_error` from `rng_intrinsics`. Returns
    (quat_wxyz (n, 4), translation (n, 3) m, points (n_pt, 3) m, intrinsics (num_params,))."""
    from ..geometry import so3_np

    n_img = len(geo["quat_wxyz"])
    tie_points = geo["tie_points"]
    centers0 = geo["centers"] + r.normal(0, INIT_POSITION_SIGMA_M, (n_img, 3))
    dq = so3_np.quat_from_axis_angle(r.normal(0, np.deg2rad(INIT_ATTITUDE_SIGMA_DEG), (n_img, 3)))
    R0 = np.einsum("iab,ibc->iac", so3_np.matrix_from_quat(dq),
                   so3_np.matrix_from_quat(geo["quat_wxyz"]))
    quat0 = so3_np.quat_from_matrix(R0)
    trans0 = -np.einsum("iab,ib->ia", R0, centers0)
    points0 = tie_points + r.normal(0, INIT_POINT_SIGMA_M, tie_points.shape)
    intr0 = geo["intrinsics"].copy()
    if intrinsics_error:
        intr0 = _perturbed_intrinsics(geo["model"], intr0, intrinsics_error, rng_intrinsics)
    return quat0, trans0, points0, intr0


def make_control_block(*, seed: int = 0, design: BlockDesign | None = None, num_gcp: int = 9,
                       num_check: int = 4, tie_sigma_px: float = 1.0, marker_sigma_px: float = 1.0,
                       gcp_sigma_xy_m: float = 0.05, gcp_sigma_z_m: float = 0.1,
                       position_sigma_xy_m: float | None = None,
                       position_sigma_z_m: float | None = None,
                       intrinsics_error: Mapping | None = DEFAULT_INTRINSICS_ERROR,
                       blunder: Mapping | None = None, small: bool = True) -> ControlBlock:
    """A simulated nadir block with GCPs, check points and known group sigmas (module docstring).

    Args:
        seed: non-negative int; draws every random error (the geometry stays the design's).
        design: the flight, camera (a registered COLMAP model) and terrain; None takes
            `SMALL_DESIGN` (18 images, a few hundred tie points) or `LARGE_DESIGN` by `small`.
            Its own GCP and check layouts are ignored: the control points are placed here.
        num_gcp, num_check: control points (GCPs first; is_check True for the last num_check),
            placed within `design.gcp_inset_m` of the block edge.
        tie_sigma_px, marker_sigma_px: image noise (px, per coordinate) of tie and marker
            observations.
        gcp_sigma_xy_m, gcp_sigma_z_m: survey noise (m) of the control coordinates; also the
            sigmas written into `control.sigma`.
        position_sigma_xy_m, position_sigma_z_m: GNSS noise (m) of the camera positions, written
            as `problem.position_prior_xyz` / `position_prior_sigma` (n_img, 3); None: no
            positions. sigma_z defaults to 1.5 x sigma_xy.
        intrinsics_error: {"focal_rel", "principal_point_px", "distortion_rel"} sigmas of the
            initial intrinsics' error (missing keys 0); None starts at the true intrinsics.
        blunder: None, {"kind": "marker", "point": p, "obs": j, "size_sigma": s} (adds
            s * marker_sigma_px in a random image direction to observation j of control point
            p) or {"kind": "gcp", "point": p, "axis": 0|1|2, "size_sigma": s} (adds s times that
            axis' survey sigma, with a random sign, to the surveyed coordinate).
        small: which default design (ignored when `design` is given).

    Returns:
        ControlBlock(problem, control, truth, blunder, sigmas).

    Raises:
        ValueError: bad counts, sigmas or blunder; a control point seen in fewer than 3 images.
    """
    from ..model import BundleProblem
    from ..io.gcp import ControlPoints

    position_sigma_z_m = _check_arguments(seed, num_gcp, num_check, tie_sigma_px, marker_sigma_px,
                                          gcp_sigma_xy_m, gcp_sigma_z_m, position_sigma_xy_m,
                                          position_sigma_z_m)
    has_pos = position_sigma_xy_m is not None

    design = design if design is not None else (SMALL_DESIGN if small else LARGE_DESIGN)
    n_ctrl = num_gcp + num_check
    geo = _geometry(design, n_ctrl)
    cam = design.camera
    rng = {k: np.random.default_rng([int(seed), k]) for k in range(7)}
    n_img = len(geo["quat_wxyz"])
    tie_points, obs_true = geo["tie_points"], geo["obs_pixels"]
    ctrl_xyz, views = geo["control_xyz"], geo["views"]
    m_point, m_image, marker_true = geo["marker_point"], geo["marker_image"], geo["marker_pixels"]
    names = tuple([f"GCP{k + 1:02d}" for k in range(num_gcp)] + [f"CHK{k + 1:02d}" for k in range(num_check)])
    bad = np.flatnonzero(views < MIN_CONTROL_VIEWS)
    if bad.size:
        g = int(bad[0])
        raise ValueError(f"control point {names[g]} at {np.round(ctrl_xyz[g], 1).tolist()} m is seen in "
                         f"{int(views[g])} image(s) (< {MIN_CONTROL_VIEWS}); increase gcp_inset_m or the "
                         f"overlap of the design.")
    image_names = tuple(f"img_{i:04d}_{g}.jpg" for i, g in enumerate(geo["image_group"]))

    # the random errors, one stream each
    obs_pixels = obs_true + rng[_TIE].normal(0, tie_sigma_px, obs_true.shape)
    marker_pixels = marker_true + rng[_MARKER].normal(0, marker_sigma_px, marker_true.shape)
    sigma_ctrl = np.tile([gcp_sigma_xy_m, gcp_sigma_xy_m, gcp_sigma_z_m], (n_ctrl, 1)).astype(np.float64)
    surveyed = ctrl_xyz + rng[_SURVEY].normal(size=(n_ctrl, 3)) * sigma_ctrl
    record = None
    if blunder is not None:
        record = _apply_blunder(blunder, views, names, image_names, m_point, m_image, marker_pixels,
                                surveyed, sigma_ctrl, marker_sigma_px, rng[_BLUNDER])

    # initial state: centres, attitudes and points off the truth, intrinsics slightly wrong
    quat0, trans0, points0, intr0 = _initial_state(geo, intrinsics_error, rng[_INIT],
                                                   rng[_INTRINSICS])

    pos = {}
    if has_pos:
        sig_pos = np.tile([position_sigma_xy_m, position_sigma_xy_m, position_sigma_z_m], (n_img, 1))
        pos = dict(position_prior_xyz=geo["centers"] + rng[_POSITION].normal(size=(n_img, 3)) * sig_pos,
                   position_prior_sigma=sig_pos.astype(np.float64))
    problem = BundleProblem(
        model=geo["model"], intrinsics=intr0[None, :], image_camera=np.zeros(n_img, np.int64),
        quat_wxyz=quat0, translation=trans0, points=points0, obs_pixels=obs_pixels,
        obs_image=geo["obs_image"].astype(np.int64), obs_point=geo["obs_point"].astype(np.int64),
        image_names=image_names, camera_sizes=np.array([[cam.width_px, cam.height_px]]),
        origin=np.zeros(3), meta={"sim": f"control block: {n_img} images, {len(tie_points)} tie points, "
                                          f"{len(obs_pixels)} observations"}, **pos)
    control = ControlPoints(
        names=names, xyz=surveyed, sigma=sigma_ctrl, is_check=np.arange(n_ctrl) >= num_gcp,
        obs_point=m_point.copy(), obs_image_name=tuple(image_names[i] for i in m_image),
        obs_pixels=marker_pixels, crs=None, source="<make_control_block>")
    truth = dict(model=geo["model"], **{k: geo[k].copy() for k in (
        "intrinsics", "quat_wxyz", "translation", "centers")}, points=tie_points.copy(),
        obs_pixels=obs_true.copy(), control_xyz=ctrl_xyz.copy(), marker_pixels=marker_true.copy())
    sigmas = dict(tie_px=float(tie_sigma_px), marker_px=float(marker_sigma_px),
                  gcp_xy_m=float(gcp_sigma_xy_m), gcp_z_m=float(gcp_sigma_z_m),
                  position_xy_m=None if not has_pos else float(position_sigma_xy_m),
                  position_z_m=None if not has_pos else float(position_sigma_z_m))
    return ControlBlock(problem=problem, control=control, truth=truth, blunder=record, sigmas=sigmas)
