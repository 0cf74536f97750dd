"""What a compiled solve returns, typed: `SolveOutput` (and its `CovarianceOutput`).

Both are equinox Modules, so `jax.vmap` over `ba.make_core`'s function batches every leaf
(a leading trial axis) and `jax.tree_util.tree_map(np.asarray, out)` brings one to the host.
Fields read by name (`out.final_cost`); `out["final_cost"]` is the same read, kept for
scripts written against the earlier dict, and falls through to the covariance's fields.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import equinox as eqx
from jaxtyping import Array, Bool, Float, Int

from .data import Unknowns


class CovarianceOutput(eqx.Module):
    """The posterior covariance at the solution (`ba.covariance.posterior_covariance`).
    camera_cov_unscaled: S^-1 (n_c, n_c), zero on held columns (omega in rad, t in m,
    intrinsics in their units; multiply by sigma0^2); W (n_obs, m, 3), Vinv (n_pt, 3, 3),
    active (n_pt,), cmask (n_c,): the Schur blocks the point covariances are built from;
    pd: the factor is finite; redundancy: conditions minus free unknowns; sigma0: the a
    posteriori standard deviation of unit weight (unitless); intrinsics_cov: sigma0^2 S^-1
    over the intrinsic columns (their units squared).

    On the selected-inverse path (`ba.covariance.covariance_inverse`) the compiled part
    returns S itself as `reduced_coo` (rows, cols, vals) with camera_cov_unscaled and
    intrinsics_cov None; `ba.covariance.finish_selected` then sets camera_cov_unscaled on
    the host (a `selected_inverse.SelectedCovariance`; intrinsics_cov stays None)."""

    W: Float[Array, "n_obs m 3"]
    Vinv: Float[Array, "n_pt 3 3"]
    active: Bool[Array, " n_pt"]
    cmask: Float[Array, " n_c"]
    pd: Bool[Array, ""]
    redundancy: Float[Array, ""]
    sigma0: Float[Array, ""]
    camera_cov_unscaled: Any = None
    intrinsics_cov: Float[Array, "kc kc"] | None = None
    reduced_coo: tuple | None = None


class SolveOutput(eqx.Module):
    """One solve's outcome. y: the unknowns at the end; costs 0.5 |r|^2 at the start and
    the end; num_steps / num_accepted count the loop's steps (the first evaluates the
    start); termination: `lm.Termination` code; max_steps_reached / nonfinite / successful:
    optimistix's verdict; intrinsics, quat_wxyz (unit, cam_from_world), translation (m),
    points (m): the problem's parameters at y (pose rows are the solve's pose blocks);
    covariance: with `SolveOptions(covariance=True)`, else None."""

    y: Unknowns
    initial_cost: Float[Array, ""]
    final_cost: Float[Array, ""]
    num_steps: Int[Array, ""]
    num_accepted: Int[Array, ""]
    termination: Int[Array, ""]
    max_steps_reached: Bool[Array, ""]
    nonfinite: Bool[Array, ""]
    successful: Bool[Array, ""]
    intrinsics: Float[Array, "n_cam num_params"] | None = None
    quat_wxyz: Float[Array, "n_img 4"] | None = None
    translation: Float[Array, "n_img 3"] | None = None
    points: Float[Array, "n_pt 3"] | None = None
    covariance: CovarianceOutput | None = None

    def with_solution(self, sol: dict) -> "SolveOutput":
        """The output with the problem's parameters (`data.solution`) filled in."""
        return dataclasses.replace(self, **sol)

    def with_covariance(self, cov: CovarianceOutput) -> "SolveOutput":
        return dataclasses.replace(self, covariance=cov)

    def __getitem__(self, name: str):
        if name in _OWN:
            return getattr(self, name)
        if self.covariance is not None and name in _COV:
            return getattr(self.covariance, name)
        raise KeyError(name)

    def __contains__(self, name: str) -> bool:
        return name in _OWN or (self.covariance is not None and name in _COV)


_OWN = frozenset(f.name for f in dataclasses.fields(SolveOutput))
_COV = frozenset(f.name for f in dataclasses.fields(CovarianceOutput))
