"""The solver's compile cache stays bounded (jaxcal.runtime.executables): least recently used
values leave first, and above MAP_SHARE of the kernel's memory-map limit the older half and
JAX's caches are dropped before a build. The premise is checked too: each loaded XLA:CPU
executable holds memory maps of its own, which are returned when it is dropped."""

import gc
import sys
import warnings
from collections import OrderedDict

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.runtime import executables as ex

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc (Linux)")


@pytest.fixture
def fresh(monkeypatch):
    monkeypatch.setattr(ex, "_COMPILED", OrderedDict())
    monkeypatch.setattr(ex, "_BUILT", set())
    monkeypatch.setattr(ex, "_WARNED", [False])
    return ex


def _put(cache, n, what="solve"):
    """cached() of a build that compiles nothing, for input length n: (value, build_s)."""
    return cache.cached(what, lambda st, options, x: ("value", x.shape), "st", "opt", np.zeros(n))


def test_least_recently_used_values_leave_first(fresh, monkeypatch):
    monkeypatch.setattr(fresh, "MAX_ENTRIES", 3)
    monkeypatch.setattr(fresh, "map_usage", lambda: (10, 1000))
    for n in (1, 2, 3):
        _put(fresh, n)
    assert _put(fresh, 1)[1] == 0.0  # a hit, now the most recent
    _put(fresh, 4)  # evicts 2, the least recently used
    shapes = [v[1] for v in fresh._COMPILED.values()]
    assert shapes == [(3,), (1,), (4,)]
    assert len(fresh.built_keys(("solve",))) == 4  # what was built, kept or not
    assert _put(fresh, 2)[1] > 0.0  # built again


def test_map_pressure_drops_the_older_half_and_warns_once(fresh, monkeypatch):
    usage = [(10, 100)]
    monkeypatch.setattr(fresh, "map_usage", lambda: usage[0])
    for n in range(1, 7):
        _put(fresh, n)
    assert len(fresh._COMPILED) == 6
    usage[0] = (60, 100)  # above MAP_SHARE = 0.5
    cleared = []
    monkeypatch.setattr(jax, "clear_caches", lambda: cleared.append(1))
    with pytest.warns(RuntimeWarning, match="vm.max_map_count"):
        _put(fresh, 7)
    assert [v[1] for v in fresh._COMPILED.values()] == [(4,), (5,), (6,), (7,)] and cleared
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per process
        _put(fresh, 8)
    usage[0] = (40, 100)
    _put(fresh, 9)  # below the share: nothing dropped
    assert len(fresh._COMPILED) == 4


def test_loaded_executables_hold_memory_maps_until_dropped():
    usage = ex.map_usage()
    assert usage is not None and 0 < usage[0] < usage[1]
    gc.collect()
    before = ex.map_usage()[0]
    exes = [jax.jit(lambda x, k=k: jnp.cumsum(x) * k).lower(jnp.ones(k + 3)).compile()
            for k in range(20)]
    held = ex.map_usage()[0]
    assert held - before >= 20  # at least one map per executable (about 18 on XLA:CPU here)
    del exes
    gc.collect()
    assert ex.map_usage()[0] < held - 10
