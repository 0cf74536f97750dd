"""The solve across several devices: observations and points sharded (`jax.sharding`).

`solve(..., options=SolveOptions(devices=N))` runs the ordinary compiled solve with its inputs
placed by `NamedSharding`s on a one-axis mesh ("d") of the first N devices JAX sees:

* every per-observation array (the reprojection term's pixels, weights, image / point / group
  indices and columns, and the plan's copies of those indices) split along the observation
  axis: each device projects, differentiates and forms the W = Jc^T Jp blocks of its share;
* the points (start values and mask) split along the point axis when N divides their number;
* everything else (cameras, priors, the plan's image-pair lists) replicated.

XLA's SPMD partitioner turns the per-image and per-point segment sums over observations into
per-device partial sums reduced across the devices (all-reduce), so each device holds the whole
reduced camera system, which is factored replicated (it is n_c x n_c, small beside the
observations). Results equal the single-device solve to rounding (the sums are added in another
order): tests/ba/test_sharding.py checks 1e-10 on 4 simulated CPU devices
(XLA_FLAGS=--xla_force_host_platform_device_count=4).

Observations are padded to a multiple of N with copies of observation 0 at weight 0: no
residual, no Jacobian, no ray support, not counted as a condition; only the structure's n_obs
changes (the plan's pair lists never reference the padding).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..data import ProblemData
from ..plan import Structure

AXIS = "d"
_BASE_OBS_FIELDS = ("pixels", "weight", "obs_img", "obs_pt", "obs_grp", "obs_cols")
_INDEX_OBS_FIELDS = ("obs_img", "obs_pt", "obs_grp", "obs_cols")


def _obs_fields(rep) -> tuple:
    """The reprojection term's per-observation fields (its robust flags where it has them)."""
    return _BASE_OBS_FIELDS + (() if rep.robust is None else ("robust",))


def devices_for(n: int):
    """The first n devices of JAX's default backend; ValueError when it has fewer."""
    devs = jax.devices()
    if n < 1:
        raise ValueError(f"SolveOptions(devices={n}) must be >= 1.")
    if n > len(devs):
        seen = ", ".join(f"{d.platform}:{d.id}" for d in devs)
        raise ValueError(f"SolveOptions(devices={n}): JAX sees {len(devs)} device(s) ({seen}). On a "
                         "CPU, XLA_FLAGS=--xla_force_host_platform_device_count=N (set before jax "
                         "starts) simulates N devices.")
    return devs[:n]


def pad_observations(st: Structure, data: ProblemData, multiple: int) -> tuple[Structure, ProblemData]:
    """Observations padded to a multiple of `multiple` (copies of observation 0, weight 0)."""
    n = st.n_obs
    pad = (-n) % multiple
    if pad == 0 or n == 0:
        return st, data

    def grow(a):
        return jnp.concatenate([a, jnp.broadcast_to(a[:1], (pad,) + a.shape[1:])])

    rep = data.reprojection
    fields = _obs_fields(rep)
    new_rep = [grow(getattr(rep, f)) for f in fields]
    new_rep[1] = new_rep[1].at[n:].set(0.0)  # weight
    data = eqx.tree_at(lambda d: tuple(getattr(d.reprojection, f) for f in fields), data,
                       tuple(new_rep))
    data = eqx.tree_at(lambda d: tuple(getattr(d.index, f) for f in _INDEX_OBS_FIELDS), data,
                       tuple(grow(getattr(data.index, f)) for f in _INDEX_OBS_FIELDS))
    return dataclasses.replace(st, n_obs=n + pad), data


def shard(st: Structure, data: ProblemData, n_devices: int) -> tuple[Structure, ProblemData]:
    """(structure, data) for a solve on `n_devices` devices (module docstring)."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    mesh = Mesh(np.array(devices_for(n_devices)), (AXIS,))
    st, data = pad_observations(st, data, n_devices)
    split, whole = NamedSharding(mesh, P(AXIS)), NamedSharding(mesh, P())
    data = jax.device_put(data, whole)
    fields = _obs_fields(data.reprojection)
    obs = tuple(getattr(data.reprojection, f) for f in fields) + tuple(
        getattr(data.index, f) for f in _INDEX_OBS_FIELDS)
    data = eqx.tree_at(lambda d: tuple(getattr(d.reprojection, f) for f in fields)
                       + tuple(getattr(d.index, f) for f in _INDEX_OBS_FIELDS),
                       data, tuple(jax.device_put(a, split) for a in obs))
    if st.n_pt and st.n_pt % n_devices == 0:
        data = eqx.tree_at(lambda d: (d.points, d.point_mask), data,
                           (jax.device_put(data.points, split), jax.device_put(data.point_mask, split)))
    return st, data
