"""Variance components, redundancy numbers and data snooping on synthetic blocks whose truth is
known (jaxcal.sim.control_block): the redundancy numbers against finite differences of the
adjustment itself (perturb one observation, re-solve: dv/dl = -r), blunders of 8-10 sigma in a
marker and in a GCP coordinate found and named, the estimated group sigmas against the sigmas
the simulation drew with, and the ray test of diagnose_control (a GCP whose rays do not meet)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from jaxcal.block.adjust import block_options, prepare_block, run_block
from jaxcal.block.control import diagnose_control
from jaxcal.block.estimation import adjust_estimated
from jaxcal.block.statistics import block_statistics, loss_consistency
from jaxcal.sim.control_block import make_control_block

TIGHT = block_options(loss="trivial", ftol=1e-14, xtol=1e-14, gtol=1e-16)


def _prep(cb, marker_px=None):
    return prepare_block(cb.problem, cb.control, None,
                         marker_sigma_px=marker_px or cb.sigmas["marker_px"])


@pytest.fixture(scope="module")
def solved():
    cb = make_control_block(seed=3, position_sigma_xy_m=1.0)
    prep = _prep(cb)
    run = run_block(prep, options=TIGHT)
    stats = block_statistics(run.result, prep, prep.marker_obs, "trivial", 1.0)
    return prep, run, stats


def _resolve(prep, run, **changes):
    """Re-solve from the solution with the prepared block's data changed."""
    init = prep.initial.replace(**changes)
    p2 = dataclasses.replace(prep, initial=init, xyz=changes.get("gcp_xyz", prep.xyz))
    run2 = run_block(p2, options=TIGHT, start=run.result.problem.replace(**changes))
    return p2, block_statistics(run2.result, p2, prep.marker_obs, "trivial", 1.0)


def test_marker_redundancy_equals_the_finite_difference_of_its_residual(solved):
    prep, run, stats = solved
    g = stats.groups["marker"]
    o = int(prep.obs_index[2][1])
    i = int(np.flatnonzero(g.owner == o)[0])
    d = 0.05
    px = np.array(prep.initial.obs_pixels, copy=True)
    px[o, 0] += d
    _, st2 = _resolve(prep, run, obs_pixels=px)
    fd = -(st2.groups["marker"].e[i, 0] - g.e[i, 0]) * prep.marker_sigma_px / d
    assert 0.05 < g.r[i, 0] < 0.99
    assert abs(fd - g.r[i, 0]) < 2e-3


def test_gcp_and_position_redundancy_equal_finite_differences(solved):
    prep, run, stats = solved
    j = 4
    sz = prep.sigma[j, 2]
    xyz = prep.xyz.copy()
    xyz[j, 2] += 0.01
    _, st2 = _resolve(prep, run, gcp_xyz=xyz)
    fd = -(st2.groups["gcp"].e[j, 2] - stats.groups["gcp"].e[j, 2]) * sz / 0.01
    assert abs(fd - stats.groups["gcp"].r[j, 2]) < 2e-3
    i = 5
    ps = np.asarray(prep.initial.position_prior_sigma)[i, 0]
    pos = np.array(prep.initial.position_prior_xyz, copy=True)
    pos[i, 0] += 0.05
    _, st3 = _resolve(prep, run, position_prior_xyz=pos)
    fd = -(st3.groups["position"].e[i, 0] - stats.groups["position"].e[i, 0]) * ps / 0.05
    assert abs(fd - stats.groups["position"].r[i, 0]) < 2e-3
    # the redundancy numbers of all groups add up to the total (rows minus unknowns)
    comps = stats.components()
    assert sum(c[1] for c in comps.values()) == pytest.approx(stats.total_redundancy, rel=1e-9)


def test_a_marker_blunder_is_rejected_and_named():
    cb = make_control_block(seed=7, marker_sigma_px=1.5, gcp_sigma_xy_m=0.1, gcp_sigma_z_m=0.2,
                            blunder={"kind": "marker", "point": 3, "obs": 1, "size_sigma": 10})
    est = adjust_estimated(_prep(cb, 1.0))
    assert [r.kind for r in est.rejections] == ["marker"]
    r = est.rejections[0]
    assert r.point == cb.blunder["name"] and r.image == cb.blunder["image"]
    assert r.w and abs(r.w) > r.critical
    assert est.run.roles[r.point] == "gcp"  # one observation out, the point stays a GCP
    assert all(s <= 60 for s in est.steps)
    row = next(m for m in est.markers if m["point"] == r.point and m["image"] == r.image)
    assert row["status"] == "rejected"
    # no other marker beyond 5x its estimated sigma unless rejected
    ms = next(c.sigma_estimated for c in est.components if c.group == "marker")
    assert all(m["residual_px"] <= 5 * ms for m in est.markers if m["status"] != "rejected")


def test_a_gcp_coordinate_blunder_rejects_the_point():
    cb = make_control_block(seed=8, gcp_sigma_xy_m=0.05, gcp_sigma_z_m=0.1,
                            blunder={"kind": "gcp", "point": 4, "axis": 2, "size_sigma": 10})
    est = adjust_estimated(_prep(cb), accuracy="file")
    assert [(r.kind, r.point, r.axis) for r in est.rejections] == [("gcp", cb.blunder["name"], "Z")]
    assert est.run.roles[cb.blunder["name"]] == "rejected"
    row = next(r for r in est.run.control if r["name"] == cb.blunder["name"])
    # its discrepancy from its own rays shows the blunder (10 sigma = 1 m), never a fitted value
    assert abs(row["dz_m"]) > 0.5


def test_without_snooping_nothing_is_rejected_and_the_blunder_stays():
    cb = make_control_block(seed=8, gcp_sigma_xy_m=0.05, gcp_sigma_z_m=0.1,
                            blunder={"kind": "gcp", "point": 4, "axis": 2, "size_sigma": 10})
    est = adjust_estimated(_prep(cb), accuracy="file", snooping=False)
    assert est.rejections == [] and est.run.roles[cb.blunder["name"]] == "gcp"


def test_variance_components_recover_the_simulated_sigmas():
    cb = make_control_block(seed=11, tie_sigma_px=1.0, marker_sigma_px=2.5, gcp_sigma_xy_m=0.5,
                            gcp_sigma_z_m=0.8, position_sigma_xy_m=2.0, position_sigma_z_m=3.0)
    prep = _prep(cb, 1.0)  # marker a priori 1 px, GCPs at 5 / 10 cm: both far off
    prep = dataclasses.replace(prep, sigma=np.tile([0.05, 0.05, 0.1], (len(prep.names), 1)))
    est = adjust_estimated(prep, snooping=False)
    got = {c.group: c for c in est.components}
    assert got["tie"].sigma_estimated == pytest.approx(1.0, rel=0.1)
    assert got["marker"].sigma_estimated == pytest.approx(2.5, rel=0.25)
    assert got["position_xy"].sigma_estimated == pytest.approx(2.0, rel=0.4)
    # the GCP groups are few rows: determined, and within their sampling spread
    assert got["gcp_xy"].determined and 0.25 < got["gcp_xy"].sigma_estimated < 1.0
    assert max(est.steps) <= 60


def test_the_robust_tie_loss_is_consistent_for_gaussian_residuals():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(200000, 2))
    s = np.sum(r * r, axis=1)
    from jaxcal.ba.residuals import rho

    got = float(np.mean(np.asarray(rho("cauchy", s, 2.0)))) / 2.0
    assert loss_consistency("cauchy", 2.0) == pytest.approx(got, rel=0.01)
    assert loss_consistency("trivial", 1.0) == 1.0


def test_diagnose_control_rejects_a_gcp_whose_rays_do_not_meet():
    cb = make_control_block(seed=2)
    c = cb.control
    px = np.array(c.obs_pixels, copy=True)
    bad = np.flatnonzero(c.obs_point == 5)
    px[bad[0]] += (150.0, -120.0)  # a target clicked on in the wrong place in one image
    _, diag = diagnose_control(cb.problem, dataclasses.replace(c, obs_pixels=px))
    row = next(r for r in diag.per_point if r["name"] == c.names[5])
    assert row["status"].startswith("rejected") and c.names[5] not in diag.usable
    assert all(n in diag.usable for i, n in enumerate(c.names) if i != 5)
