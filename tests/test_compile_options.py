"""jaxcal.runtime.compile.compile_lowered: the solver's executables are compiled without XLA:CPU's
YNNPACK reduce fusions (a kernel of their own per small reduction), unless the user's
XLA_FLAGS choose the YNN fusion types."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal import _compile


def _lowered():
    A, e = jnp.ones((3000, 2, 9)), jnp.ones((3000, 2))  # a Jacobian's rows times residuals
    return jax.jit(lambda A, e: jnp.sum(A * e[:, :, None], axis=1)).lower(A, e)


def test_reductions_stay_in_xla_fusions(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    lowered = _lowered()
    if "ynn_fusion" not in lowered.compile().as_text():
        pytest.skip("this jaxlib makes no YNN reduce fusions")
    exe = _compile.compile_lowered(lowered, "cpu")
    assert "ynn_fusion" not in exe.as_text()
    np.testing.assert_array_equal(exe(jnp.ones((3000, 2, 9)), jnp.ones((3000, 2))),
                                  np.full((3000, 9), 2.0))


def test_user_flags_and_other_platforms_keep_xla_defaults(monkeypatch):
    lowered = _lowered()
    default = lowered.compile().as_text().count("ynn_fusion")
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_experimental_ynn_fusion_type=")
    assert _compile.compile_lowered(lowered, "cpu").as_text().count("ynn_fusion") == default
    monkeypatch.delenv("XLA_FLAGS")
    assert _compile.compile_lowered(lowered, "gpu").as_text().count("ynn_fusion") == default
