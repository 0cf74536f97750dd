"""The circle-fit + PCA baseline: exact on exact circles and noise-free sessions (closed-form
geometry as reference), and it refuses positions that span too little of the circle."""

import numpy as np
import pytest

from jaxcal.turntable.baseline import arc_span_deg, circle_pca_axis, fit_circle_3d
from jaxcal.turntable.simulate import simulate_session


def test_circle_fit_recovers_an_exact_circle_from_a_short_arc():
    rng = np.random.default_rng(1)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c, r = np.array([0.1, -0.2, 0.7]), 0.043
    a = np.radians(np.linspace(10, 70, 6))
    P = c + r * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    c_fit, r_fit, n_fit, rms = fit_circle_3d(P)
    np.testing.assert_allclose(c_fit, c, atol=1e-12)
    assert abs(r_fit - r) < 1e-12 and abs(abs(n_fit @ n) - 1) < 1e-12 and rms < 1e-12


def test_baseline_is_exact_on_noise_free_corners():
    s = simulate_session(2, noise_px=0.0)
    b = circle_pca_axis(s.model, s.params, s.corner_views(np.arange(0, 24, 3)))
    assert b.direction_source == "centres"
    assert np.degrees(np.arccos(min(1.0, b.direction @ s.direction))) < 1e-6  # same sign too
    np.testing.assert_allclose(b.point_m, s.point_m, atol=1e-7)
    d = np.radians(b.angle_deg - s.angle_deg[::3])
    assert np.max(np.abs(np.sin(d))) < 1e-8 and np.all(np.cos(d) > 0)


def test_baseline_direction_sign_follows_the_encoder():
    s = simulate_session(2, noise_px=0.0)
    views = s.corner_views(np.arange(0, 24, 3))
    b = circle_pca_axis(s.model, s.params, views, angle_deg=-s.angle_deg[::3])
    assert b.direction @ s.direction < -0.999


def test_positions_spanning_too_little_of_the_circle_are_refused():
    assert arc_span_deg([350, 10, 20]) == pytest.approx(30.0)
    s = simulate_session(3, step_deg=2.0, num_positions=8)
    with pytest.raises(ValueError, match="span only 14.0 deg"):
        circle_pca_axis(s.model, s.params, s.corner_views())


def test_a_short_but_usable_arc_is_a_warning():
    s = simulate_session(3, step_deg=10.0, num_positions=7)  # 60 deg
    b = circle_pca_axis(s.model, s.params, s.corner_views())
    assert len(b.warnings) == 1 and "weakly determined" in b.warnings[0]
    assert 55 < b.span_deg < 65
