"""Check points of a simulated block after an adjustment: triangulation from the adjusted
cameras and the accuracy metrics (RMSE, dome fit, intrinsics error) against the truth."""

from __future__ import annotations

import numpy as np

from ..report import metrics as M
from .block import SimBlock


def evaluate(block: SimBlock, intrinsics, check_xyz_est) -> tuple[dict, np.ndarray]:
    """Check-point metrics of one adjusted block: RMSE, mean Z error, dome fit, intrinsics
    error (estimated - true). Returns (dict, (n_chk, 3) errors est - true)."""
    from ..camera import get_model

    X = np.asarray(check_xyz_est, float)
    err = X - block.check_xyz
    out = M.checkpoint_errors(X, block.check_xyz)
    out.update(M.dome_metrics(block.check_xyz, err[:, 2], block.design.width_m, block.design.height_m))
    m = get_model(block.model)
    meta = set(m.metadata_names)
    out["intrinsics_error"] = {n: float(intrinsics[i] - block.intrinsics[i])
                               for i, n in enumerate(m.param_names) if n not in meta}
    return out, err


CHECKPOINT_ITERATIONS = 8
"""Gauss-Newton steps from the true check points: from within metres of the answer they reach
machine precision in a few, and a fixed count batches under vmap (Monte Carlo trials)."""


def checkpoint_triangulator(block: SimBlock):
    """jit-compiled (intrinsics (P,), quat_wxyz (n_img, 4), translation (n_img, 3), check
    pixels (n_obs, 2)) -> check XYZ (n_chk, 3) for this block, by
    `jaxcal.geometry.triangulate` started at the true check points."""
    import jax
    import jax.numpy as jnp

    from ..geometry.triangulate import triangulate

    img, pt = jnp.asarray(block.check_obs_image), jnp.asarray(block.check_obs_point)
    x0 = jnp.asarray(block.check_xyz)
    n_chk = int(x0.shape[0])

    @jax.jit
    def tri(intr, quat, trans, pix):
        params = jnp.broadcast_to(intr, (pix.shape[0], intr.shape[-1]))
        out = triangulate(block.model, params, quat[img], trans[img], pix, pt, n_chk,
                          iterations=CHECKPOINT_ITERATIONS, points0=x0)
        return out["points"]

    return tri
