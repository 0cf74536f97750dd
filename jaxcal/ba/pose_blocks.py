"""The pose blocks of a problem as `analyze` sees them (`PoseBlocks`): which blocks there are,
which are free, how each image's pose is composed of them, and the datum in their terms.

Two kinds of problem differ only here, so `jaxcal.ba.plan.analyze` is one function:
* plain (`image_poses`): every pose row is a block; image i's pose is block i; the rows may be
  named (`BundleProblem.pose_blocks`: e.g. stations, then a hand-eye X and Y that no image
  sees);
* rig (`rig_poses`, `jaxcal.model.rig_layout`): the blocks are the sensors, then the frames;
  image i's pose is (its frame's block, its sensor's block) composed; a reference sensor
  and a sensor with sensor_free False are held; the gauge's images name their frames.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np

from .config import Gauge, Refine, SolveOptions


@dataclasses.dataclass(frozen=True, eq=False)
class PoseBlocks:
    """A problem's pose blocks for `analyze` (n_blk blocks, n_view images, P blocks per
    image)."""

    ranges: tuple[tuple[str, int], ...]  # (name, count) in block order
    quat_wxyz: np.ndarray  # (n_blk, 4) start poses of the blocks (cam_from_world style)
    translation: np.ndarray  # (n_blk, 3) m
    view_blocks: np.ndarray  # (n_view, P) int: the blocks each image's pose is composed of
    free: np.ndarray  # (n_blk,) bool: refined (Refine and, for rigs, sensor_free)
    dof_free: np.ndarray  # (n_blk, 6) 0 where Refine(fixed_pose_dofs) holds one DOF
    datum_free: np.ndarray  # (n_blk,) bool: blocks a controlled datum does not count as fixed
    gauge: Gauge  # the datum with its images as block indices
    position_free: np.ndarray  # (n_view,) bool: the block a view's position prior moves is free
    hold_hint: str  # how to hold an unobserved block (for the message)

    @property
    def composed(self) -> bool:
        """Images are compositions of several blocks (a rig)."""
        return self.view_blocks.shape[1] > 1

    def gauge_proxy(self, problem):
        """What `gauge.gauge_masks` reads, with the blocks as its "images"."""
        return types.SimpleNamespace(num_images=len(self.quat_wxyz), quat_wxyz=self.quat_wxyz,
                                     translation=self.translation, points=problem.points,
                                     gcp_xyz=problem.gcp_xyz,
                                     position_prior_xyz=problem.position_prior_xyz)


def image_poses(problem, refine: Refine, gauge: Gauge, options: SolveOptions) -> PoseBlocks:
    """Every pose row a block; image i is block i."""
    n_img = problem.num_images
    free = np.full(n_img, bool(refine.poses))
    free[list(refine.fixed_images)] = False
    dof_free = np.ones((n_img, 6))
    for i, d in refine.fixed_pose_dofs:
        if not (0 <= i < n_img and 0 <= d < 6):
            raise ValueError(f"Refine(fixed_pose_dofs=...) contains ({i}, {d}), out of range: "
                             f"there are {n_img} images and DOFs 0-5 (omega xyz, t xyz).")
        dof_free[i, d] = 0.0
    return PoseBlocks(ranges=problem.solve_pose_ranges(),
                      quat_wxyz=np.asarray(problem.quat_wxyz, np.float64),
                      translation=np.asarray(problem.translation, np.float64),
                      view_blocks=np.arange(n_img, dtype=np.int64)[:, None], free=free,
                      dof_free=dof_free, datum_free=free, gauge=gauge, position_free=free,
                      hold_hint="Hold it with Refine(fixed_images=({b},)) or remove it.")


def rig_poses(problem, refine: Refine, gauge: Gauge, options: SolveOptions) -> PoseBlocks:
    """Sensors (blocks 0..S-1), then frames (S..S+F-1); image i is (its frame, its sensor).
    Gauges: controlled (GCPs, fixed points), first_pose_and_scale(image, scale_image), which
    holds image's frame and one translation component of scale_image's frame (COLMAP's
    TWO_CAMS_FROM_WORLD on frames), or free (the covariance's datum on those frames;
    scale_image in image's frame: the next frame). Position priors are on each image's
    composed projection centre; they count for the datum where its frame is free."""
    rig = problem.rig
    n_img = problem.num_images
    S, F = rig.num_sensors, rig.num_frames
    if refine.fixed_images or refine.fixed_pose_dofs:
        raise ValueError("Refine(fixed_images=..., fixed_pose_dofs=...) address images; a rig "
                         "problem's poses are its sensors and frames: hold a sensor with "
                         "RigLayout.sensor_free, or all poses with Refine(poses=False).")
    if options.linear_solver in ("pcg", "banded_cholesky"):
        raise ValueError(f"SolveOptions(linear_solver={options.linear_solver!r}) does not take "
                         "rig problems; use 'auto', 'cholesky' or 'sparse_cholesky'.")
    if options.devices > 1:
        raise ValueError("SolveOptions(devices > 1) does not take rig problems yet.")
    if gauge.kind not in ("controlled", "first_pose_and_scale", "free"):
        raise ValueError(f"Gauge.{gauge.kind}() does not take rig problems; use "
                         "Gauge.first_pose_and_scale(image, scale_image), Gauge.free() or "
                         "Gauge.controlled().")
    sensor_free = np.asarray(rig.sensor_free, bool) & ~np.asarray(rig.sensor_is_ref, bool)
    free = np.concatenate([sensor_free, np.ones(F, bool)]) & bool(refine.poses)
    vb = rig.view_blocks()
    g = gauge
    if gauge.kind in ("first_pose_and_scale", "free"):
        for name, i in (("image", gauge.image), ("scale_image", gauge.scale_image)):
            if not 0 <= int(i) < n_img:
                raise ValueError(f"Gauge({name}={i}) must be an image in 0..{n_img - 1}.")
        b0, b1 = (S + int(rig.image_frame[int(i)]) for i in (gauge.image, gauge.scale_image))
        if b0 == b1 and gauge.kind == "free" and F > 1:
            # the free gauge's images only name the covariance's datum: the next frame
            b1 = S + (int(rig.image_frame[int(gauge.image)]) + 1) % F
        if b0 == b1:
            raise ValueError(f"Gauge: images {gauge.image} and {gauge.scale_image} are in the same "
                             "rig frame; pick a scale_image in another frame.")
        g = dataclasses.replace(gauge, image=b0, scale_image=b1)
    qb, tb = rig.block_poses()
    # sensors are never datum (their poses are rig-relative): only held frames count
    return PoseBlocks(ranges=problem.solve_pose_ranges(), quat_wxyz=qb, translation=tb,
                      view_blocks=vb, free=free, dof_free=np.ones((S + F, 6)),
                      datum_free=free | (np.arange(S + F) < S), gauge=g,
                      position_free=free[vb[:, 0]],
                      hold_hint="Hold it (RigLayout.sensor_free) or remove the frame's images.")
