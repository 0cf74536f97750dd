"""Shared session builders for the hand-eye tests (12 stations, the default 9 x 6 board:
every non-slow solve has the same shapes, so one compiled adjustment serves them all)."""

import numpy as np

from jaxcal.calib.corners_io import CornerSet, CornerView
from jaxcal.geometry import so3
from jaxcal.handeye.closed_form import ClosedForm
from jaxcal.handeye.simulate import simulate_handeye

NUM_STATIONS = 12


def session(seed=1, **kw):
    return simulate_handeye(NUM_STATIONS, seed=seed, **kw)


def corner_set(s, pixels=None):
    pixels = s.pixels if pixels is None else pixels
    views = [CornerView(n, p, s.object_points, np.arange(len(p))) for n, p in zip(s.names, pixels)]
    return CornerSet("simulated", s.width, s.height, views)


def rotation_error(R, R_true):
    """Left increment e with R = exp(e) R_true (rad), as the adjustment's omega."""
    return np.asarray(so3.log(np.asarray(R) @ np.asarray(R_true).T))


def block_errors(r, s):
    """(12,) errors of X, Y (omega rad, translation m) in the order of BLOCK_LABELS."""
    return np.concatenate([rotation_error(r.x_rotation, s.x_rotation), r.x_translation - s.x_translation,
                           rotation_error(r.y_rotation, s.y_rotation), r.y_translation - s.y_translation])


def perturbed_start(s, deg=1.0, m=0.01, seed=0):
    """A start off the truth by about `deg` per axis and `m` per axis, for X and Y."""
    import cv2

    rng = np.random.default_rng(seed)

    def rot():
        return cv2.Rodrigues(np.radians(deg) * rng.choice([-1.0, 1.0], 3))[0]

    return ClosedForm("perturbed", rot() @ s.x_rotation, s.x_translation + m * rng.choice([-1.0, 1.0], 3),
                      rot() @ s.y_rotation, s.y_translation + m * rng.choice([-1.0, 1.0], 3))
