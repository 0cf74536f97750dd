"""Moved to `jaxcal.workflows.block`; its names stay reachable from here for existing scripts.

The workflow builds on this package, so this alias resolves its names on first use instead of
importing the workflow when `jaxcal.block` loads: the block layer keeps not depending on the
workflows above it.
"""


def __getattr__(name):
    import importlib

    return getattr(importlib.import_module("jaxcal.workflows.block"), name)
