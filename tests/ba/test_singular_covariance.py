"""A system that is singular at the solution gets no covariance and a warning naming what it
leaves undetermined (by the parameter blocks' names), never NaN sigmas. The reference is the
construction: an image that sees only two points has a pose the rays cannot fix (4
conditions for 6 unknowns)."""

from __future__ import annotations

import numpy as np

import jaxcal.ba as ba
from tests.ba.synth import make_block


def test_singular_covariance_names_the_undetermined_pose():
    _, start = make_block(seed=2, n_img=5, n_pt=30, noise_px=0.3, n_gcp=4)
    weak = 2
    keep = (start.obs_image != weak) | np.isin(start.obs_point, [0, 1])
    prob = start.replace(obs_pixels=start.obs_pixels[keep], obs_image=start.obs_image[keep],
                         obs_point=start.obs_point[keep],
                         obs_sigma_px=None if start.obs_sigma_px is None else start.obs_sigma_px[keep])
    res = ba.solve(prob, refine=ba.Refine(intrinsics=()), gauge=ba.Gauge.controlled(),
                   options=ba.SolveOptions(covariance=True, max_steps=30), throw=False)
    s = res.summary
    assert res.covariance is None and res.intrinsics_report is None
    assert res.pose_sigmas() is None and res.point_sigmas() is None
    assert s.covariance_warning and "singular" in s.covariance_warning
    named = s.covariance_warning.split("undetermined", 1)[1]
    assert f"image{weak}." in named and "image0." not in named
    assert "covariance_warning" in res.report()
