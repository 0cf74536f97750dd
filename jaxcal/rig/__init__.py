"""Stereo and multi-camera rig calibration on the bundle adjuster's residual-term interface.

* `term`: `RigReprojection` (sensor_from_rig x rig_from_board pose blocks) and
  `BaselinePrior` (measured lever arms), terms of `jaxcal.ba.solve(terms=...)`;
* `adjust`: `adjust_rig`, the joint adjustment (one ba.solve), `RigSolution`;
* `calibrate`: `calibrate_rig` (detection, pairing, mono calibrations, initial extrinsics,
  joint adjustment, epipolar and ranging checks), `rig_dict` (rig.json);
* `outputs`: rig.json, OpenCV stereo YAML, ROS camera_info, Kalibr camchain, report.md;
* `synthetic`: simulated rig sessions with truth.

Heavy modules load on first use: `import jaxcal.rig` is light.
"""

_LAZY = {
    "RigReprojection": "term", "BaselinePrior": "term",
    "adjust_rig": "adjust", "RigSolution": "adjust", "RigObservations": "adjust",
    "calibrate_rig": "calibrate", "RigCalibration": "calibrate", "rig_dict": "calibrate",
    "write_rig_outputs": "outputs",
    "simulate_rig": "synthetic",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
