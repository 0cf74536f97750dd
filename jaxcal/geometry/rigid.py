"""Rigid transforms b_from_a = (quat_wxyz, translation): p_b = R(q) p_a + t.

Named by what they map: `cam_from_world` takes world points into the camera frame;
compose right to left: cam_from_world = cam_from_rig @ rig_from_world.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from . import so3


class Rigid3(eqx.Module):
    """p_b = R(quat_wxyz) p_a + translation. Leaves may carry leading batch dimensions."""

    quat_wxyz: Float[Array, "*batch 4"]
    translation: Float[Array, "*batch 3"]

    def __matmul__(self, other: "Rigid3") -> "Rigid3":
        q = so3.quat_multiply(self.quat_wxyz, other.quat_wxyz)
        t = so3.quat_rotate(self.quat_wxyz, other.translation) + self.translation
        return Rigid3(q, t)

    def apply(self, p):
        """Transform points (..., 3)."""
        return so3.quat_rotate(self.quat_wxyz, p) + self.translation

    def inverse(self) -> "Rigid3":
        q_inv = self.quat_wxyz * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=self.quat_wxyz.dtype)
        return Rigid3(q_inv, -so3.quat_rotate(q_inv, self.translation))

    def matrix(self):
        """(..., 3, 4) [R | t]."""
        return jnp.concatenate([so3.matrix_from_quat(self.quat_wxyz), self.translation[..., None]], -1)


def camera_center(cam_from_world: Rigid3):
    """Projection centre in world coordinates, C = -R^T t."""
    return cam_from_world.inverse().translation
