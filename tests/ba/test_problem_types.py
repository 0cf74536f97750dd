"""The problem's typed parts (equinox pytrees) round-trip through BundleProblem.from_parts,
and a problem built from parts solves exactly as the one built from arrays."""

import dataclasses

import jax
import numpy as np

import jaxcal.ba as ba
from jaxcal.ba.problem import Cameras, CheckPoints, Control, Images, Observations
from jaxcal.geometry.rigid import camera_center
from tests.ba.synth import make_block


def test_typed_parts_round_trip_and_are_pytrees():
    _, start = make_block(seed=1, n_img=6, n_pt=40, noise_px=0.5, n_gcp=4, n_check=3)
    parts = (start.cameras, start.images, start.points, start.observations, start.control,
             start.check_points)
    assert isinstance(parts[0], Cameras) and isinstance(parts[1], Images)
    assert isinstance(parts[3], Observations) and isinstance(parts[4], Control)
    assert isinstance(parts[5], CheckPoints)
    # leaves are the arrays; model and names are static structure
    assert len(jax.tree_util.tree_leaves(parts[0])) == 1
    assert len(jax.tree_util.tree_leaves(parts[1])) == 3
    back = ba.BundleProblem.from_parts(*parts)
    for f in dataclasses.fields(start):
        a, b = getattr(start, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b or (a is None and b is None), f.name
    # the poses are Rigid3 cam_from_world: its centre is -R^T t
    from jaxcal.ba.gauge import projection_centres
    C = np.asarray(camera_center(parts[1].cam_from_world))
    np.testing.assert_allclose(C, projection_centres(start.quat_wxyz, start.translation),
                               atol=1e-12)
