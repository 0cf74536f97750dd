"""Camera rigs inside the bundle adjustment (COLMAP 4 rigs and frames).

A rig problem is a `BundleProblem` whose `rig` is a `RigLayout`: image i was taken by sensor
`image_sensor[i]` in frame `image_frame[i]`, and its pose is composed, not free:

    cam_from_world_i = sensor_from_rig[s] @ rig_from_world[f],
    R_i = R_s R_f,  t_i = R_s t_f + t_s.

The solve's pose blocks are then the sensors (blocks 0..S-1) and the frames (blocks S..S+F-1),
and every observation's camera-side columns are its frame's pose, its sensor's pose and its
intrinsic group (m = 12 + k; `jaxcal.ba.terms.RigViewReprojection`). A reference sensor's
pose is the identity and held; `sensor_free[s]` says whether a non-reference sensor's
sensor_from_rig is refined (COLMAP's refine_sensor_from_rig). The problem's own per-image
poses must equal the composition (`RigLayout.compose`): they are the start the reports and
writers read, and the solve writes the adjusted composition back.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry import so3_np


@dataclasses.dataclass(frozen=True, eq=False)
class RigLayout:
    """Sensors and frames of a rig problem (see module docstring). Quaternions w, x, y, z."""

    image_sensor: np.ndarray  # (n_img,) int, index into the sensors
    image_frame: np.ndarray  # (n_img,) int, index into the frames
    sensor_quat_wxyz: np.ndarray  # (S, 4) sensor_from_rig
    sensor_translation: np.ndarray  # (S, 3) m
    sensor_free: np.ndarray  # (S,) bool; a reference sensor is never free
    sensor_is_ref: np.ndarray  # (S,) bool; its pose is the identity
    frame_quat_wxyz: np.ndarray  # (F, 4) rig_from_world
    frame_translation: np.ndarray  # (F, 3) m

    @property
    def num_sensors(self) -> int:
        return int(len(self.sensor_quat_wxyz))

    @property
    def num_frames(self) -> int:
        return int(len(self.frame_quat_wxyz))

    def block_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(quat_wxyz (S + F, 4), translation (S + F, 3)) of the solve's pose blocks."""
        return (np.concatenate([self.sensor_quat_wxyz, self.frame_quat_wxyz]).astype(np.float64),
                np.concatenate([self.sensor_translation, self.frame_translation]).astype(np.float64))

    def view_blocks(self) -> np.ndarray:
        """(n_img, 2) pose blocks of each image: (frame block, sensor block)."""
        return np.stack([self.num_sensors + np.asarray(self.image_frame, np.int64),
                         np.asarray(self.image_sensor, np.int64)], axis=1)

    def compose(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-image cam_from_world (quat_wxyz (n_img, 4), translation (n_img, 3))."""
        s = np.asarray(self.image_sensor, np.int64)
        f = np.asarray(self.image_frame, np.int64)
        Rs = so3_np.matrix_from_quat(np.asarray(self.sensor_quat_wxyz, np.float64))[s]
        Rf = so3_np.matrix_from_quat(np.asarray(self.frame_quat_wxyz, np.float64))[f]
        R = Rs @ Rf
        t = np.einsum("nij,nj->ni", Rs, np.asarray(self.frame_translation, np.float64)[f])
        t = t + np.asarray(self.sensor_translation, np.float64)[s]
        return so3_np.quat_from_matrix(R), t

    def with_blocks(self, quat_wxyz, translation) -> "RigLayout":
        """The layout with new block poses (S + F rows, the solve's order)."""
        S = self.num_sensors
        q, t = np.asarray(quat_wxyz, np.float64), np.asarray(translation, np.float64)
        return dataclasses.replace(self, sensor_quat_wxyz=q[:S], sensor_translation=t[:S],
                                   frame_quat_wxyz=q[S:], frame_translation=t[S:])

    def validate(self, n_img: int) -> None:
        """ValueError naming the field for inconsistent shapes, indices or reference poses."""
        S, F = self.num_sensors, self.num_frames
        for name, want in (("image_sensor", (n_img,)), ("image_frame", (n_img,)),
                           ("sensor_quat_wxyz", (S, 4)), ("sensor_translation", (S, 3)),
                           ("sensor_free", (S,)), ("sensor_is_ref", (S,)),
                           ("frame_quat_wxyz", (F, 4)), ("frame_translation", (F, 3))):
            if np.shape(getattr(self, name)) != want:
                raise ValueError(f"RigLayout.{name} must have shape {want}, got "
                                 f"{np.shape(getattr(self, name))}.")
        for name, n in (("image_sensor", S), ("image_frame", F)):
            a = np.asarray(getattr(self, name))
            bad = np.flatnonzero((a < 0) | (a >= n))
            if bad.size:
                raise ValueError(f"RigLayout.{name}[{int(bad[0])}] = {int(a[bad[0]])} is out of "
                                 f"range 0..{n - 1}.")
        ref = np.asarray(self.sensor_is_ref, bool)
        if np.any(ref & np.asarray(self.sensor_free, bool)):
            s = int(np.flatnonzero(ref & np.asarray(self.sensor_free, bool))[0])
            raise ValueError(f"RigLayout: sensor {s} is a rig's reference sensor (identity "
                             "sensor_from_rig) and cannot be free; set sensor_free[s] = False.")
        q = np.asarray(self.sensor_quat_wxyz, np.float64)[ref]
        t = np.asarray(self.sensor_translation, np.float64)[ref]
        if q.size and (np.max(np.abs(np.abs(q[:, 0]) - 1.0)) > 1e-12 or np.max(np.abs(t)) > 0):
            raise ValueError("RigLayout: a reference sensor's sensor_from_rig must be the "
                             "identity (quat (1, 0, 0, 0), translation 0).")
