"""Network design (`jaxcal design`): the differentiable plan geometry equals the simulator's truth
(at the initial plan and at the designed values, via the BlockDesign `design_for` writes); the
predicted covariance at the simulator's actual detections equals the bundle adjuster's own
posterior covariance (sparse Schur, a separate code path) divided by sigma0^2; the gradient
equals central finite differences; the command's contract and its bad-input lines.

One small block (120 m x 120 m at 80 m, 35 images, 200 candidate tie points, 3 x 3 check
points) for every fast test, so the prediction compiles once per shape."""

import json

import jax
import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.design import network as N
from jaxcal.sim.block import BlockDesign, NoiseSpec, draw_noise, make_problem, simulate_block
from jaxcal.sim.config import load_suite
from jaxcal.sim.dome import Scenario, scenario_inputs
from jaxcal.sim.terrain import Terrain

DESIGN = BlockDesign(width_m=120.0, length_m=120.0, height_m=80.0, num_tie_points=200, check_per_side=3,
                     oblique_every=4, tilt_deg=3.0,
                     terrain=Terrain(kind="undulating", amplitude_m=3.0, wavelength_m=200.0))
NOISE = NoiseSpec(sigma_px=0.5, position_sigma_m=3.0)
SC = Scenario("small", design=DESIGN, noise=NOISE)
VARY = ("height_m", "oblique_tilt_deg")

CONFIG = """title = "small design test"
[defaults]
trials = 1
[defaults.block]
width_m = 120.0
length_m = 120.0
height_m = 80.0
num_tie_points = 200
check_per_side = 3
oblique_every = 4
tilt_deg = 3.0
[defaults.block.terrain]
kind = "undulating"
amplitude_m = 3.0
wavelength_m = 200.0
[defaults.noise]
sigma_px = 0.5
position_sigma_m = 3.0
[[scenario]]
name = "small"
"""


@pytest.fixture(scope="module")
def net():
    return N.build_network(SC, VARY)


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("design") / "plan.toml"
    p.write_text(CONFIG)
    assert load_suite(p).scenarios[0].design == DESIGN
    return p


def _truth_matches(net, x, block):
    R, C, X = (np.asarray(a) for a in N.geometry(net, x))
    R_cw = np.transpose(R, (0, 2, 1))
    t_cw = -np.einsum("iab,ib->ia", R_cw, C)
    np.testing.assert_allclose(C, block.centers, atol=1e-9)
    np.testing.assert_allclose(t_cw, block.translation, atol=1e-8)
    g, c = len(net.gcp_xy), len(net.check_xy)
    np.testing.assert_allclose(X[:g + c], block.points[:g + c], atol=1e-9)
    # the simulator keeps the candidates seen in >= min_track images: a subset, same coordinates
    tie = X[g + c:]
    for p in block.points[g + c:]:
        assert np.abs(tie - p).sum(1).min() < 1e-8
    return X


def test_geometry_is_the_simulators_truth(net):
    block = simulate_block(DESIGN)
    assert net.num_images == block.num_images == 35
    _truth_matches(net, net.x0, block)


def test_designed_values_fly_the_same_stations(net):
    x = np.array([95.0, 41.0])
    d = N.design_for(net, x)
    assert (d.height_m, d.oblique_tilt_deg) == (95.0, 41.0)
    assert d.forward_overlap != DESIGN.forward_overlap  # same stations, higher: more overlap
    _truth_matches(net, x, simulate_block(d))


def test_prediction_equals_the_adjusters_posterior_covariance(net):
    """Hard weights = the simulated detections; reference = ba.solve's covariance of the check
    twins and intrinsics at a solve of a noisy draw, / sigma0^2 (covariance at the estimate, so
    agreement to ~1e-3, not 1e-9)."""
    from jaxcal.sim._solve import solve_problem

    block = simulate_block(DESIGN)
    _, _, X = (np.asarray(a) for a in N.geometry(net, net.x0))
    col = np.array([int(np.abs(X - p).sum(1).argmin()) for p in block.points])
    w = np.zeros((net.num_images, len(X)))
    w[block.obs_image, col[block.obs_point]] = 1.0
    pred = jax.jit(lambda x, w: N.predict(net, x, weights=w))(net.x0, w)
    intr0, prior, names = scenario_inputs(SC, block, None)
    prob = make_problem(block, NOISE, draws=draw_noise(block, NOISE, [0, 0]), intrinsics=intr0,
                        intrinsic_prior=prior)
    out = solve_problem(prob, names, point_cov_idx=block.check_twin_point)
    assert out.termination == "converged"
    ref = out.point_cov / out.sigma0**2
    np.testing.assert_allclose(np.asarray(pred["check_cov"])[:, 2, 2], ref[:, 2, 2], rtol=2e-3)
    np.testing.assert_allclose(np.asarray(pred["check_cov"])[:, 0, 0], ref[:, 0, 0], rtol=2e-3)
    order = [net.free_names.index(n) for n in out.cov_names]
    mine = np.sqrt(np.diag(np.asarray(pred["intrinsic_cov"])))[order]
    np.testing.assert_allclose(mine, np.sqrt(np.diag(out.intrinsic_cov)) / out.sigma0, rtol=2e-3)
    # the soft (expected) visibility predicts within a few per cent of this one draw
    soft = np.asarray(jax.jit(lambda x: N.predict(net, x)["check_cov"])(net.x0))
    assert abs(np.sqrt(soft[:, 2, 2].mean() / ref[:, 2, 2].mean()) - 1) < 0.05


def test_gradient_equals_finite_differences(net):
    f = jax.jit(lambda x: N.objective_value("z_sigma_rms", net, N.predict(net, x)))
    g = np.asarray(jax.jit(jax.grad(lambda x: N.objective_value("z_sigma_rms", net, N.predict(net, x))))(net.x0))
    for i, h in enumerate((0.01, 0.005)):  # m, deg
        e = np.zeros(2)
        e[i] = h
        fd = (float(f(net.x0 + e)) - float(f(net.x0 - e))) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-5)
    assert np.all(g != 0)


def test_design_command_contract(config, tmp_path):
    out = tmp_path / "out"
    rc = main(["design", "--config", str(config), "--objective", "z_sigma_rms", "--vary",
               "oblique_tilt_deg,height_m", "--grid", "4", "--trials", "0", "--bounds",
               "height_m=60:110,oblique_tilt_deg=10:45", "--out", str(out)])
    assert rc == 0
    r = json.loads((out / "design.json").read_text())
    for k in ("objective", "initial", "optimised", "evaluations", "grid_baseline", "montecarlo"):
        assert k in r
    assert set(r["initial"]["params"]) == set(r["optimised"]["params"]) == {"oblique_tilt_deg", "height_m"}
    assert r["initial"]["params"] == {"oblique_tilt_deg": 30.0, "height_m": 80.0}
    assert r["optimised"]["value"] <= r["initial"]["value"]
    assert 60 <= r["optimised"]["params"]["height_m"] <= 110
    assert {"best_value", "evaluations"} <= set(r["grid_baseline"]) and r["grid_baseline"]["evaluations"] == 16
    assert r["montecarlo"] is None
    # design.toml is a scenario file jaxcal simulate runs: it flies the designed geometry
    sc = load_suite(out / "design.toml").scenarios[0]
    net = N.build_network(SC, VARY)
    x = np.array([r["optimised"]["params"]["height_m"], r["optimised"]["params"]["oblique_tilt_deg"]])
    _truth_matches(net, x, simulate_block(sc.design))
    f = jax.jit(lambda x: N.objective_value("z_sigma_rms", net, N.predict(net, x)))
    assert float(f(x)) == pytest.approx(r["optimised"]["value"], rel=1e-12)
    for name in ("report.md", "plan.png", "history.png", "sigma_map.png"):
        assert (out / name).stat().st_size > 0
    assert "mm" in (out / "report.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--vary", "wind_speed"], "--vary wind_speed: unknown; the variables are"),
    (["--vary", "second_height_m"], "does not depend on second_height_m: the plan has no second grid"),
    (["--objective", "f_sigma_max"], "--objective 'f_sigma_max' is unknown"),
    (["--objective", "k4_sigma"], "k4 is held in scenario 'small'"),
    (["--bounds", "height_m=500:600"], "infeasible --bounds height_m=500:600"),
    (["--bounds", "height_m=90:60"], "write NAME=LO:HI with LO < HI"),
    (["--bounds", "tilt_deg=0:10"], "--bounds tilt_deg: not varied"),
    (["--choices", "oblique_every=four"], "'four' is not a int"),
    (["--choices", "speed=1,2"], "--choices speed: not a discrete plan choice"),
    (["--max-images", "20"], "infeasible constraints: every choice was ruled out (as planned: 35 images > --max-images 20)"),
    (["--scenario", "nope"], "--scenario 'nope' is not in"),
    (["--trials", "1"], "--trials must be 0"),
])
def test_bad_input_one_line(config, tmp_path, capsys, argv, message):
    rc = main(["design", "--config", str(config), "--trials", "0", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_no_datum_and_no_obliques_are_refused(tmp_path):
    p = tmp_path / "free.toml"
    p.write_text(CONFIG.replace("position_sigma_m = 3.0", 'position_sigma_m = "none"')
                 .replace("oblique_every = 4", 'oblique_every = 4\ngcp_layout = "none"'))
    rc = main(["design", "--config", str(p), "--trials", "0", "--out", str(tmp_path / "o")])
    assert rc == 2
    p2 = tmp_path / "nadir.toml"
    p2.write_text(CONFIG.replace("oblique_every = 4\n", ""))
    with pytest.raises(ValueError, match="the datum is undefined"):
        N.check_datum(N.build_network(load_suite(p).scenarios[0], ("height_m",)))
    with pytest.raises(ValueError, match="does not depend on oblique_tilt_deg: the plan has no oblique"):
        N.build_network(load_suite(p2).scenarios[0], ("oblique_tilt_deg",))


@pytest.mark.slow  # CI time: 49 s on 2 cores (two structures compile)
def test_a_nadir_plan_with_the_contracts_vary_adds_obliques_as_a_choice(tmp_path):
    """The contract's --vary oblique_tilt_deg,height_m on a nadir-only plan: obliques (every
    4th station) join as a choice beside the nadir plan, and the report says so."""
    p = tmp_path / "nadir.toml"
    p.write_text(CONFIG.replace("oblique_every = 4\n", ""))
    out = tmp_path / "out"
    assert main(["design", "--config", str(p), "--vary", "oblique_tilt_deg,height_m", "--grid", "3",
                 "--trials", "0", "--bounds", "height_m=60:110", "--out", str(out)]) == 0
    r = json.loads((out / "design.json").read_text())
    assert [c["label"] for c in r["choices"]] == ["oblique_every=0", "oblique_every=4"]
    nadir = load_suite(p).scenarios[0].design
    assert r["choices"][0]["varied"] == ["height_m"]
    assert r["initial"]["num_images"] == simulate_block(nadir).num_images
    assert r["notes"] and "oblique_every = 4" in (out / "report.md").read_text()
