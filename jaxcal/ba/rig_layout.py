"""Moved to `jaxcal.model.rig_layout`; the name stays importable from here for existing scripts."""

from ..model.rig_layout import RigLayout as RigLayout
