"""--device: every command takes it; gpu where JAX sees none is one line naming what it sees;
cpu and auto (no GPU here) put computations on the CPU; the library call says the same."""

from __future__ import annotations

import jax
import pytest

import jaxcal
from jaxcal.cli import build_parser, main

HAS_GPU = any(d.platform == "gpu" for d in jax.devices())


def test_every_command_has_the_device_option():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert any("--device" in a.option_strings for a in p._actions), name


@pytest.mark.skipif(HAS_GPU, reason="a GPU is present")
def test_gpu_without_a_gpu_is_one_line(tmp_path, capsys):
    rc = main(["models", "--json", "--device", "gpu"])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("jaxcal models: error: --device gpu: JAX sees no GPU (it sees cpu:0")
    with pytest.raises(ValueError, match="JAX sees no GPU"):
        jaxcal.use_device("gpu")


def test_cpu_and_auto(capsys):
    try:
        assert jaxcal.use_device("cpu").platform == "cpu"
        assert main(["models", "--json", "--device", "cpu"]) == 0
        assert jaxcal.use_device("auto").platform == ("gpu" if HAS_GPU else "cpu")
        with pytest.raises(ValueError, match="unknown"):
            jaxcal.use_device("tpu")
    finally:
        jax.config.update("jax_default_device", None)
