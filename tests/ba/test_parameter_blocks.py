"""Named parameter blocks (`jaxcal.model.blocks.ParameterLayout`, `Plan.layout`): every
camera-side column has one name, the layout's column count is the plan's, and messages and
covariance labels call a block by its name (a rig's frame, a hand-eye X), not by a pose row.
Host-side only: no solve is compiled here."""

from __future__ import annotations

import numpy as np
import pytest

import jaxcal.ba as ba
from jaxcal.camera import get_model
from jaxcal.model.blocks import POINT, POSE, ParameterLayout
from tests.ba.synth import make_block


def _problem():
    _, start = make_block(seed=1, n_img=5, n_pt=30, noise_px=0.3, n_gcp=4)
    return start


def test_layout_names_every_column_once():
    prob = _problem()
    plan = ba.analyze(prob, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    lay, st = plan.layout, plan.structure
    assert lay.n_c == st.n_c
    labels = lay.labels(np.arange(st.n_c))
    assert len(set(labels)) == st.n_c
    assert labels[:6] == [f"image0.{c}" for c in POSE.components]
    # image i's columns are 6 i .. 6 i + 5 and the groups follow: the solver's flat order
    r, i, c = lay.column(6 * 3 + 4)
    assert (r.name, i, r.kind.components[c]) == ("image", 3, "ty")
    model_names = get_model(prob.model).param_names
    first_intr = lay.label(6 * prob.num_images)
    assert first_intr == f"camera0.{model_names[st.intr_cols[0]]}"
    assert lay.find("point").kind is POINT and lay.find("point").count == prob.num_points
    with pytest.raises(IndexError):
        lay.column(st.n_c)


def test_named_pose_blocks_name_messages_and_rows():
    prob = _problem()
    n = prob.num_images
    # one more pose row that no observation sees, named "X"
    q = np.concatenate([prob.quat_wxyz, prob.quat_wxyz[:1]])
    t = np.concatenate([prob.translation, prob.translation[:1] + 0.1])
    named = prob.replace(quat_wxyz=q, translation=t,
                         image_camera=np.concatenate([prob.image_camera, [0]]),
                         pose_blocks=(("station", n), ("X", 1)))
    named.validate()
    assert named.pose_index("X") == n and named.pose_index("station", 2) == 2
    with pytest.raises(ValueError, match="^X has no observations"):
        ba.analyze(named, ba.Refine(), ba.Gauge.controlled(), ba.SolveOptions())
    plan = ba.analyze(named, ba.Refine(fixed_images=(n,)), ba.Gauge.controlled(),
                      ba.SolveOptions())
    assert plan.layout.label(6 * n + 1) == "X.wy"
    assert plan.layout.describe_pose(1) == "station 1"
    assert plan.layout.pose_index("X") == n


def test_pose_block_names_are_checked():
    prob = _problem()
    n = prob.num_images
    for blocks, msg in (((("image", n - 1),), "sum to"), ((("a", 2), ("a", n - 2)), "twice"),
                        ((("camera", n),), "reserved")):
        with pytest.raises(ValueError, match=msg):
            prob.replace(pose_blocks=blocks).validate()


def test_rig_layout_is_sensors_then_frames():
    # two sensors, three frames: images (frame f, sensor s)
    layout = ParameterLayout.build((("sensor", 2), ("frame", 3)), 2, ("f", "cx"), 10)
    assert layout.n_c == 6 * 5 + 2 * 2
    assert layout.label(6 * 2) == "frame0.wx"
    assert layout.label(6 * 5 + 3) == "camera1.cx"
    assert layout.describe_pose(4) == "frame 2"
    assert layout.pose_index("frame", 1) == 3
