"""Rotation-axis (turntable, rotary stage) calibration relative to a camera.

`calibrate_axis` (adjust.py) adjusts the axis as one constrained bundle adjustment (terms of
`jaxcal.ba.solve`, term.py); `circle_pca_axis` (baseline.py) is Niu et al.'s circle fit + PCA
on the same corners; `simulate_session` (simulate.py) renders sessions with truth.
"""

from .baseline import BaselineResult as BaselineResult
from .baseline import circle_pca_axis as circle_pca_axis
from .simulate import TurntableSession as TurntableSession
from .simulate import simulate_session as simulate_session
