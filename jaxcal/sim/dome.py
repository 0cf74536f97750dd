"""Dome-effect experiments: scenarios (block + control + calibration mode), one runner, metrics.

Calibration modes (all solved by `jaxcal.ba` under `Gauge.controlled()`):
  "self"          (a) on-the-job self-calibration, `refine` free, started from the nominal
                  camera (EXIF focal length, centred principal point, zero distortion);
  "precal_fixed"  (b) pre-calibration held fixed (from a simulated checkerboard session
                  calibrated with jaxcal, optionally with a relative focal error, e.g. drift);
  "precal_prior"  (c) pre-calibration as a weighted prior (its posterior covariance times
                  `prior_scale`^2), self-calibration of `refine` on top;
  "dk1_fixed"     (d) the true camera with k1 + dk1, held fixed: the dome law;
  "truth_fixed"   the true camera held fixed (reference).
"""

from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np

from .._json import to_json
from ..report import metrics as M
from .terrain import Terrain
from .block import BlockDesign, NoiseSpec, SimBlock, draw_noise, make_problem, simulate_block
from .checkpoints import checkpoint_triangulator, evaluate
from .montecarlo import METHODS as MC_METHODS, run_trials
from .precal import CheckerboardSession, PreCalibration, simulate_precalibration

MODES = ("self", "precal_fixed", "precal_prior", "dk1_fixed", "truth_fixed")

_REFINE = {
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "METASHAPE_FRAME": ("f", "cx", "cy", "k1", "k2", "k3", "p1", "p2"),
}


def default_refine(model: str) -> tuple[str, ...]:
    """Parameters a UAV self-calibration usually frees for `model` (focal, principal point,
    k1-k3, p1, p2 where the model has them)."""
    if model in _REFINE:
        return _REFINE[model]
    from ..camera import get_model

    m = get_model(model)
    return tuple(n for n in m.param_names if n in ("f", "fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2"))


def focal_name(model: str) -> str:
    from ..camera import get_model

    return get_model(model).focal_names[0]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One experiment: a block design, noise and control, and a calibration mode (see module).

    refine: intrinsics free in "self"/"precal_prior" (None: `default_refine(model)`).
    dk1: k1 error for "dk1_fixed". precal_focal_error: relative focal error of the
    pre-calibration (0.004 = +0.4 %). prior_scale: inflation of the pre-calibration sigma.
    use_gcp: GCP priors on (False: GCPs are plain tie points). trials: Monte Carlo trials
    (independent noise; trial 0 is also solved with full covariance). mc_method: "batched"
    (all trials on one shared linearisation, `ba.batched`), "vmap" (one vmapped LM solve) or
    "loop" (reuses the single compiled solve). loss: robust loss of the
    solve ("cauchy" etc., for noise with outliers).
    """

    name: str
    description: str = ""
    design: BlockDesign = BlockDesign()
    noise: NoiseSpec = NoiseSpec()
    calibration: str = "self"
    refine: tuple[str, ...] | None = None
    dk1: float = 0.0
    precal_focal_error: float = 0.0
    prior_scale: float = 1.0
    use_gcp: bool = True
    trials: int = 1
    seed: int = 0
    shared_structure: bool = True
    mc_method: str = "batched"
    loss: str = "trivial"

    def __post_init__(self):
        if self.calibration not in MODES:
            raise ValueError(f"Scenario {self.name!r}: calibration={self.calibration!r} must be one of {MODES}.")
        if self.mc_method not in MC_METHODS:
            raise ValueError(f"Scenario {self.name!r}: mc_method must be one of {', '.join(MC_METHODS)}, "
                             f"got {self.mc_method!r}.")
        if self.trials < 1:
            raise ValueError(f"Scenario {self.name!r}: trials must be >= 1, got {self.trials}.")
        if self.refine is not None:
            object.__setattr__(self, "refine", tuple(self.refine))

    @property
    def model(self) -> str:
        return self.design.camera.model

    def free_names(self) -> tuple[str, ...]:
        if self.calibration in ("self", "precal_prior"):
            return self.refine if self.refine is not None else default_refine(self.model)
        return ()

    def replace(self, **kw) -> "Scenario":
        return dataclasses.replace(self, **kw)


@dataclasses.dataclass(eq=False)
class ScenarioResult:
    """Metrics (JSON-able dict), check-point errors (mean over trials, for plots), the block."""

    scenario: Scenario
    metrics: dict
    check_errors: np.ndarray  # (n_chk, 3) est - true (m), mean over the Monte Carlo trials
    block: SimBlock
    trial_metrics: list


_BLOCKS: dict = {}


def get_block(design: BlockDesign) -> SimBlock:
    """simulate_block with a small cache (designs are frozen/hashable)."""
    if design not in _BLOCKS:
        if len(_BLOCKS) > 16:
            _BLOCKS.clear()
        _BLOCKS[design] = simulate_block(design)
    return _BLOCKS[design]


def _nominal_intrinsics(block: SimBlock) -> np.ndarray:
    """What a user starts self-calibration from: EXIF focal length, image-centre principal
    point, zero distortion."""
    from ..camera import get_model

    cam = block.design.camera
    m = get_model(block.model)
    return m.initial_params(cam.width_px, cam.height_px, cam.focal_mm / cam.pixel_pitch_mm)


def scenario_inputs(sc: Scenario, block: SimBlock, precal: PreCalibration | None):
    """(initial intrinsics, intrinsic prior (mean, cov) or None, free names) for the mode.

    The held modes ("precal_fixed", "dk1_fixed", "truth_fixed") refine no intrinsics: the
    solver's masks hold them, so they come back bitwise. Free/fixed is data in the solver, so
    every mode of one block shares one compiled solve as long as the prior term is present in
    all of them: with `sc.shared_structure` (default) the modes without a prior carry one of
    infinite variance, which has no information (exactly no prior). "precal_prior" uses the
    pre-calibration's covariance times `prior_scale`^2; parameters free now but not estimated
    in the lab get no prior.
    """
    from ..camera import get_model

    m = get_model(sc.model)
    truth = block.intrinsics
    if sc.calibration == "self":
        p = _nominal_intrinsics(block)
    elif sc.calibration == "truth_fixed":
        p = truth.copy()
    elif sc.calibration == "dk1_fixed":
        p = truth.copy()
        p[m.index("k1")] += sc.dk1
    else:
        if precal is None:
            raise ValueError(f"Scenario {sc.name!r} ({sc.calibration}) needs a pre-calibration.")
        pc = precal.with_focal_error(sc.precal_focal_error, sc.model) if sc.precal_focal_error else precal
        p = pc.params.copy()
    free = sc.refine if sc.refine is not None else default_refine(sc.model)
    fixed_mode = sc.calibration in ("precal_fixed", "dk1_fixed", "truth_fixed")
    names = () if fixed_mode else free
    if sc.calibration == "precal_prior":
        cov = pc.cov_full * sc.prior_scale**2
        for n in free:
            i = m.index(n)
            if cov[i, i] <= 0:  # not estimated in the lab: no prior on it
                cov[i, :] = cov[:, i] = 0.0
                cov[i, i] = np.inf
        return p, (p.copy(), cov), free
    if not sc.shared_structure:
        return p, None, names
    return p, (p.copy(), np.diag(np.full(m.num_params, np.inf))), names


def _corr(names, cov, a, b):
    if a not in names or b not in names:
        return None
    c = M.correlation_from_cov(cov)
    return float(c[names.index(a), names.index(b)])


def dome_significance(amplitudes) -> dict:
    """The dome over Monte Carlo trials: {"dome_amplitude_m": mean, "dome_amplitude_se_m":
    standard error of the mean (None for one draw), "dome_significant": |mean| > 2 SE (None
    for one draw), "dome_shape": "dome" / "bowl" / "not significant", "dome_draws": n,
    "dome_percent_of_height" is left to the caller}."""
    a = np.asarray(amplitudes, float)
    n = len(a)
    mean = float(a.mean())
    if n < 2:
        return {"dome_amplitude_m": mean, "dome_amplitude_se_m": None, "dome_significant": None,
                "dome_shape": "dome" if mean > 0 else "bowl", "dome_draws": n}
    se = float(a.std(ddof=1) / np.sqrt(n))
    sig = bool(abs(mean) > 2 * se)
    return {"dome_amplitude_m": mean, "dome_amplitude_se_m": se, "dome_significant": sig,
            "dome_shape": ("dome" if mean > 0 else "bowl") if sig else "not significant", "dome_draws": n}


def geometry_label(d: BlockDesign) -> str:
    """'nadir', 'nadir + obliques', 'nadir + cross strips', ... with D and H."""
    parts = ["nadir"]
    if d.oblique_every:
        parts.append(f"obliques {d.oblique_tilt_deg:g} deg")
    if d.cross_strips or d.double_grid:
        parts.append("cross strips" if d.cross_strips else "double grid")
    if d.second_height_m:
        parts.append(f"2nd height {d.second_height_m:g} m")
    return f"{' + '.join(parts)}, D={d.width_m:g} m, H={d.height_m:g} m"


def run_scenario(sc: Scenario, *, precal: PreCalibration | None = None, progress=None,
                 monte_carlo: bool = True) -> ScenarioResult:
    """Simulate, adjust and evaluate one scenario; trials > 1 adds a vmapped Monte Carlo."""
    from ._solve import solve_problem

    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    block = get_block(sc.design)
    intr0, prior, names = scenario_inputs(sc, block, precal)
    estimated = sc.calibration in ("self", "precal_prior")
    draws0 = draw_noise(block, sc.noise, [sc.seed, 0])
    problem = make_problem(block, sc.noise, draws=draws0, intrinsics=intr0, intrinsic_prior=prior,
                           gcp=sc.use_gcp)
    t1 = time.perf_counter()
    out = solve_problem(problem, names, point_cov_idx=block.check_twin_point, loss=sc.loss)
    t_solve = time.perf_counter() - t1
    tri = checkpoint_triangulator(block)
    import jax.numpy as jnp

    X = tri(jnp.asarray(out.intrinsics), jnp.asarray(out.quat_wxyz), jnp.asarray(out.translation),
            jnp.asarray(problem.check_obs_pixels))
    met, err = evaluate(block, out.intrinsics, X)
    fn = focal_name(sc.model)
    met.update(
        name=sc.name, description=sc.description, calibration=sc.calibration,
        num_images=block.num_images, num_oblique=block.image_group.count("oblique"),
        num_points=block.num_points, num_observations=block.num_observations,
        num_gcps=len(block.gcp_point) if sc.use_gcp else 0,
        position_sigma_m=sc.noise.position_sigma_m, width_m=sc.design.width_m,
        height_m=sc.design.height_m, rms_px=out.rms_px, termination=out.termination,
        iterations=out.iterations, sigma0=out.sigma0,
        compile_time_s=float(out.result.summary.compile_time_s),
        solve_time_s=out.solve_time_s,
        corr_f_k1=_corr(out.cov_names, out.intrinsic_cov, fn, "k1") if estimated else None,
        corr_k1_k2=_corr(out.cov_names, out.intrinsic_cov, "k1", "k2") if estimated else None,
        corr_k1_k3=_corr(out.cov_names, out.intrinsic_cov, "k1", "k3") if estimated else None,
        corr_cx_p1=_corr(out.cov_names, out.intrinsic_cov, "cx", "p1") if estimated else None,
        corr_f_cx=_corr(out.cov_names, out.intrinsic_cov, fn, "cx") if estimated else None,
        corr_k2_k3=_corr(out.cov_names, out.intrinsic_cov, "k2", "k3") if estimated else None,
        intrinsics_sigma=({n: float(np.sqrt(out.intrinsic_cov[i, i])) for i, n in enumerate(out.cov_names)}
                          if len(out.cov_names) and estimated else {}),
        dk1=sc.dk1 if sc.calibration == "dk1_fixed" else None,
        precal_focal_error=sc.precal_focal_error if sc.calibration.startswith("precal") else None,
        geometry=geometry_label(sc.design),
    )
    if out.point_cov is not None and len(out.point_cov):
        sz = np.sqrt(out.point_cov[:, 2, 2])
        met["z_sigma_posterior_m"] = float(np.sqrt(np.mean(sz**2)))
        met["xy_sigma_posterior_m"] = float(np.sqrt(np.mean(out.point_cov[:, 0, 0] + out.point_cov[:, 1, 1])))
    trial_metrics = [dict(met)]
    if sc.trials > 1 and monte_carlo:
        say(f"  {sc.name}: Monte Carlo, {sc.trials} trials")
        mc = run_trials(block, sc, intr0, prior, names, sc.trials, triangulate=tri, method=sc.mc_method)
        trial_metrics = mc["trials"]
        met["monte_carlo"] = mc["summary"]
        # pooled over trials: the expected accuracy of this configuration
        met["z_rmse_m"] = mc["summary"]["z_rmse_m"]["pooled"]
        met["xy_rmse_m"] = mc["summary"]["xy_rmse_m"]["pooled"]
        # dome, mean Z and the heat map from all trials too, not from trial 0's draw
        err = mc["check_errors"].mean(axis=0)
        met.update(M.dome_metrics(block.check_xyz, err[:, 2], sc.design.width_m, sc.design.height_m))
        met["z_mean_m"] = mc["summary"]["z_mean_m"]["mean"]
    met.update(dome_significance([t["dome_amplitude_m"] for t in trial_metrics]))
    met["dome_percent_of_height"] = 100.0 * met["dome_amplitude_m"] / sc.design.height_m
    met["time_s"] = time.perf_counter() - t0
    met["solve_call_s"] = t_solve
    se = met["dome_amplitude_se_m"]
    dome = f"{1000 * met['dome_amplitude_m']:+.1f}" + ("" if se is None else f" +- {1000 * se:.1f}")
    say(f"  {sc.name}: Z RMSE {1000 * met['z_rmse_m']:.1f} mm, dome {dome} mm ({met['dome_shape']}), "
        f"{met['time_s']:.1f} s")
    return ScenarioResult(scenario=sc, metrics=met, check_errors=err, block=block,
                          trial_metrics=trial_metrics)


def precalibrate(design: BlockDesign, refine: tuple[str, ...] | None = None,
                 session: CheckerboardSession = CheckerboardSession(), *,
                 use_cache: bool = True) -> PreCalibration:
    """The lab pre-calibration of the design's camera (simulated checkerboard session,
    calibrated with jaxcal; the stored result of that same computation when available)."""
    from .precal import cached_precalibration

    names = refine if refine is not None else default_refine(design.camera.model)
    if use_cache:
        return cached_precalibration(design.camera, names, session)
    return simulate_precalibration(design.camera, names, session)


def dome_law_entry(res: ScenarioResult) -> dict:
    """{"dk1", "width_m", "height_m", "predicted_m", "measured_m"} of a dk1_fixed result."""
    sc = res.scenario
    pred = M.predicted_dome_m(sc.dk1, sc.design.width_m, sc.design.height_m)
    meas = res.metrics["dome_amplitude_m"]
    return {"dk1": sc.dk1, "width_m": sc.design.width_m, "height_m": sc.design.height_m,
            "predicted_m": pred, "measured_m": meas,
            "ratio": meas / pred if pred else None, "name": sc.name,
            "geometry": geometry_label(sc.design)}


# ----------------------------------------------------------------------------- suites


@dataclasses.dataclass(frozen=True)
class Suite:
    """A set of scenarios compared on one report, plus dome-law checks (dk1_fixed scenarios)
    and the lab session used by pre-calibration scenarios."""

    title: str
    scenarios: tuple[Scenario, ...]
    dome_law: tuple[Scenario, ...] = ()
    session: CheckerboardSession = CheckerboardSession()
    description: str = ""


def demo_suite(quick: bool = False) -> Suite:
    """The standard comparison of `jaxcal demo` on one default block.

    Block: 200 x 200 m at 100 m (20 MP 1-inch camera, 75/60 % overlap, 45 nadir images),
    gently undulating terrain, 4 corner GCPs and standalone GNSS (3 m) as the weak control,
    0.5 px image noise. quick: fewer tie points, one trial per scenario. The dome law: a dk1
    sweep on the nadir block and dk1 = +-0.005 on the oblique and cross-strip blocks (one
    (D, H); tests/sim/test_dome_solver.py checks two more).
    """
    terrain = Terrain(kind="undulating", amplitude_m=4.0, wavelength_m=260.0)
    base = BlockDesign(width_m=200.0, length_m=200.0, height_m=100.0, terrain=terrain,
                       num_tie_points=500 if quick else 1200, gcp_layout="corners",
                       check_per_side=6)
    weak = NoiseSpec(sigma_px=0.5, position_sigma_m=3.0)
    rtk = NoiseSpec(sigma_px=0.5, position_sigma_m=0.025)
    trials = 1 if quick else 3
    obl = base.replace(oblique_every=4, oblique_tilt_deg=30.0)
    cross = base.replace(cross_strips=2)
    S = functools.partial(Scenario, mc_method="loop")  # trials reuse the compiled single solve
    scen = (
        S("nadir_selfcal", "nadir block, self-calibration, corner GCPs + GNSS", base, weak, "self", trials=trials),
        S("precal_fixed", "nadir block, lab pre-calibration held fixed", base, weak, "precal_fixed", trials=trials),
        S("precal_prior", "nadir block, pre-calibration as prior (sigma x3) + self-cal", base, weak,
          "precal_prior", prior_scale=3.0, trials=trials),
        S("selfcal_obliques", "self-cal + obliques (every 4th station, 30 deg)", obl, weak, "self", trials=trials),
        S("selfcal_cross_strips", "self-cal + 2 cross strips", cross, weak, "self", trials=trials),
        S("selfcal_rtk", "nadir block, self-cal + RTK camera positions (2.5 cm)", base, rtk, "self", trials=trials),
        S("precal_fixed_f_drift", "pre-calibration held fixed, f off by +0.4 % (thermal drift)", base, weak,
          "precal_fixed", precal_focal_error=0.004, trials=trials),
        S("selfcal_obliques_rtk", "self-cal + obliques + RTK", obl, rtk, "self", trials=trials),
        S("precal_fixed_f_drift_rtk", "pre-cal fixed, f +0.4 %, RTK positions", base, rtk,
          "precal_fixed", precal_focal_error=0.004, trials=trials),
    )
    # dome law: k1 + dk1 held fixed, a dk1 sweep on the nadir block and dk1 = +-0.005 on the
    # oblique and cross-strip blocks. Every law solve shares the compiled solve of its block's
    # scenarios (quick: the nadir sweep with the weak control of precal_fixed; default: corner
    # GCPs only, as nadir_selfcal_gcp_only; the other blocks with the weak control of their
    # self-calibration scenarios), so the sweep costs solves, not compiles.
    gcp_only = NoiseSpec(sigma_px=0.5)
    law_noise = weak if quick else gcp_only
    law = [S(f"dk1_{s:+g}", "true camera with k1 + dk1 held fixed", base, law_noise, "dk1_fixed", dk1=s)
           for s in (0.005, -0.005, 0.0025, -0.0025)]
    law += [S(f"dk1_{s:+g}_{tag}", f"true camera with k1 + dk1 held fixed, {tag.replace('_', ' ')}", d, weak,
              "dk1_fixed", dk1=s)
            for tag, d in (("obliques", obl), ("cross_strips", cross)) for s in (0.005, -0.005)]
    if not quick:
        scen = scen + (S("nadir_selfcal_gcp_only", "nadir block, self-calibration, 4 corner GCPs, no GNSS",
                         base, gcp_only, "self", trials=trials),)
    return Suite("jaxcal dome-effect demo", scen, tuple(law),
                 description="Self-calibration of a nadir UAV block vs pre-calibration, obliques, "
                             "cross strips and RTK camera positions, and the dk1 dome law.")


def _ratio(a, b):
    return float(a / b) if (a is not None and b not in (None, 0)) else None


def findings(scen: dict, law: list) -> dict:
    """The comparisons users ask for, from scenario metrics keyed by name (None if absent).

    "z_rmse" ratios use the realised check-point RMSE (pooled over trials); "z_sigma" ratios
    the solver's posterior sigma of check-point heights (the expected RMSE, free of the luck
    of one noise draw).
    """
    def get(name, key):
        return scen.get(name, {}).get(key)

    pairs = {
        "nadir_selfcal_over_obliques": ("nadir_selfcal", "selfcal_obliques"),
        "nadir_selfcal_over_rtk": ("nadir_selfcal", "selfcal_rtk"),
        "nadir_selfcal_over_cross_strips": ("nadir_selfcal", "selfcal_cross_strips"),
        "nadir_selfcal_over_precal_fixed": ("nadir_selfcal", "precal_fixed"),
        "nadir_selfcal_over_precal_prior": ("nadir_selfcal", "precal_prior"),
        "precal_drift_over_obliques": ("precal_fixed_f_drift", "selfcal_obliques"),
        "precal_drift_rtk_over_obliques_rtk": ("precal_fixed_f_drift_rtk", "selfcal_obliques_rtk"),
    }
    f = {}
    for k, (a, b) in pairs.items():
        f[f"z_rmse_ratio_{k}"] = _ratio(get(a, "z_rmse_m"), get(b, "z_rmse_m"))
    for k, (a, b) in pairs.items():
        if "drift" not in k:  # a biased (drifted) calibration has no honest posterior sigma
            f[f"z_sigma_ratio_{k}"] = _ratio(get(a, "z_sigma_posterior_m"), get(b, "z_sigma_posterior_m"))
    f["z_sigma_ratio_nadir_selfcal_gcp_only_over_obliques"] = _ratio(
        get("nadir_selfcal_gcp_only", "z_sigma_posterior_m"), get("selfcal_obliques", "z_sigma_posterior_m"))
    for n in ("nadir_selfcal", "nadir_selfcal_gcp_only", "selfcal_obliques", "selfcal_cross_strips", "selfcal_rtk"):
        for c in ("corr_f_k1", "corr_k1_k2", "corr_k2_k3"):
            f[f"{c}_{n}"] = get(n, c)
    f = {k: v for k, v in f.items() if v is not None}
    if law:
        f["dome_law_max_relative_deviation"] = float(max(abs(e["measured_m"] / e["predicted_m"] - 1) for e in law))
        f["dome_law_sign_follows_dk1"] = bool(all(np.sign(e["measured_m"]) == np.sign(e["dk1"]) for e in law))
    return f


def _run_jobs(jobs, say, workers: int = 1):
    """Run the jobs, grouped by block (those on the same block share one compiled solve, so
    they run back to back); returns (results in job order, compiled solver count).

    workers 1 (or one group, or a GPU): one after another in this process. More: the groups
    in that many spawned worker processes (`jaxcal.sim.workers`), with the same numbers.
    Never from several Python threads: two XLA:CPU executions started concurrently from
    threads (the vmapped Monte Carlo solves of two blocks) can deadlock XLA's intra-op thread
    pool, with both threads waiting in `block_until_ready` forever."""
    from . import workers as W

    n = len(jobs)
    groups = W.group_jobs(jobs)
    if workers > 1 and len(groups) > 1 and W.device_platform() == "cpu":
        out, keys = W.run_parallel(run_scenario, jobs, groups, say, workers)
        return out, len(keys)  # a structure two workers both compiled counts once, as in serial
    before = W.compiled_keys()
    out = [None] * n
    for ks in groups:
        for k in ks:
            sc, pc, mc, what = jobs[k]
            say(f"[{k + 1}/{n}] {sc.name}: {what}")
            out[k] = run_scenario(sc, precal=pc, progress=say, monte_carlo=mc)
    return out, len(W.compiled_keys() - before)


def run_suite(suite: Suite, *, progress=None, trials: int | None = None, workers: int = 1) -> dict:
    """Run every scenario of `suite`; returns {"report": JSON-able dict, "results": [...],
    "dome_results": [...], "blocks": {...}}. `trials` overrides each scenario's trial count.
    workers: processes for the scenario groups (1: one after another in this process; the
    report's numbers are the same for any count, see `_run_jobs`)."""
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    scen = list(suite.scenarios)
    if trials is not None:
        scen = [s.replace(trials=trials) for s in scen]
    precal = None
    if any(s.calibration.startswith("precal") for s in scen):
        base = next(s for s in scen if s.calibration.startswith("precal"))
        say(f"pre-calibration: simulated checkerboard session ({suite.session.num_images} images)")
        precal = precalibrate(base.design, base.refine, suite.session)
        say(f"  lab calibration rms {precal.rms_px:.3f} px")
    jobs = [(sc, precal, True, f"{sc.description}") for sc in scen]
    jobs += [(sc, None, False, f"dome law, dk1 = {sc.dk1:+g}") for sc in suite.dome_law]
    done, compiled = _run_jobs(jobs, say, workers)
    results, dome_results = done[:len(scen)], done[len(scen):]
    compiles = dict(adjustments=len(jobs), blocks=len({sc.design for sc, *_ in jobs}),
                    compiled_solvers=compiled)
    say(f"solver compiles: {compiles['compiled_solvers']} for {compiles['adjustments']} "
        f"adjustments of {compiles['blocks']} blocks (fix patterns share a block's compile)")
    from .report import block_warnings

    warnings = [w for r in results + dome_results for w in block_warnings(r.metrics)]
    degenerate = {r.metrics["name"] for r in results + dome_results if block_warnings(r.metrics)}
    for w in warnings:
        say(f"warning: {w}")
    law = [dome_law_entry(r) for r in dome_results]
    by_name = {r.metrics["name"]: r.metrics for r in results if r.metrics["name"] not in degenerate}
    report = {
        "title": suite.title,
        "description": suite.description,
        "scenarios": [to_json(r.metrics) for r in results],
        "dome_law": law,
        "dome_law_scenarios": [to_json(r.metrics) for r in dome_results],
        "findings": findings(by_name, [e for e in law if e["name"] not in degenerate and e["predicted_m"]]),
        "warnings": warnings,
        "precalibration": None if precal is None else {
            "params": precal.params.tolist(), "names": list(precal.names),
            "sigma": np.sqrt(np.diag(precal.cov)).tolist(), "rms_px": precal.rms_px,
            "num_images": precal.num_images},
        "conventions": {
            "dome_amplitude_m": "centre-to-edge height error -d (D/2)^2 of the paraboloid dz = a + b x + "
                                "c y + d (x^2 + y^2) fitted to check-point Z errors; > 0 dome, < 0 bowl; "
                                "with Monte Carlo trials the mean over trials, dome_amplitude_se_m its "
                                "standard error, 'not significant' within 2 standard errors of zero",
            "xy_rmse_m": "sqrt(mean(dx^2 + dy^2)) over check points",
            "z_rmse_m": "check-point Z RMSE (pooled over Monte Carlo trials when trials > 1)",
            "z_mean_m": "mean check-point Z error (mean over Monte Carlo trials when trials > 1)",
            "dk1": "k1 error, forward convention, normalised image coordinates (estimated - true)",
            "predicted_m": "dome law dk1 D^2 / (4 H)",
        },
        "solver_compiles": compiles,
        "time_s": time.perf_counter() - t0,
    }
    blocks = {}
    for r in results + dome_results:
        blocks.setdefault(r.scenario.design, (r.scenario.name, r.block))
    return {"report": report, "results": results, "dome_results": dome_results,
            "blocks": {name: b for name, b in blocks.values()}}
