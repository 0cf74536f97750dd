"""Gradient-based design of a UAV block (`jaxcal design`): optimise continuous plan variables
for a predicted-accuracy objective, enumerate discrete choices around them, compare with a brute-
force grid of the same objective, and check the designed plan by Monte Carlo with the simulator.

Search. Variables are scaled to [0, 1] between their bounds and minimised by scipy's L-BFGS-B
(bounds as box constraints) with the exact gradient of `network.predict` (jax.value_and_grad);
one evaluation = one objective value and its gradient. The grid baseline evaluates the value
alone at `grid_points`^d points (the same compiled function without the gradient). Both run on
every discrete choice; the best choice's optimum is the design.

Monte Carlo. The designed plan is written as a scenario (`design.toml`) and flown by the
simulator with `trials` independent noise draws (self-calibrating adjustment, check points
triangulated from the adjusted cameras); the realised check-point Z RMSE (pooled over trials)
is compared with the predicted Z sigma.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from pathlib import Path

import numpy as np

from . import network as N

DISCRETE = {"oblique_every": int, "cross_strips": int, "gcp_layout": str, "double_grid": bool,
            "forward_overlap": float, "side_overlap": float}
"""Discrete plan choices that --choices may enumerate (BlockDesign fields) and their types (the
overlaps set the station count, so they are structure here, not continuous variables)."""


def parse_choices(items) -> dict:
    """["oblique_every=0,4", "gcp_layout=corners,perimeter"] -> {name: (values...)}."""
    out = {}
    for item in items or ():
        key, sep, vals = item.partition("=")
        key = key.strip()
        if not sep or not vals.strip():
            raise ValueError(f"--choices {item!r}: write NAME=V1,V2 (e.g. oblique_every=0,4).")
        if key not in DISCRETE:
            raise ValueError(f"--choices {key}: not a discrete plan choice; use one of {sorted(DISCRETE)}.")
        typ = DISCRETE[key]
        parsed = []
        for v in vals.split(","):
            v = v.strip()
            try:
                if typ is bool:
                    if v.lower() not in ("true", "false"):
                        raise ValueError
                    parsed.append(v.lower() == "true")
                else:
                    parsed.append(typ(v))
            except ValueError:
                raise ValueError(f"--choices {key}={vals}: {v!r} is not a {typ.__name__}.") from None
        out[key] = tuple(dict.fromkeys(parsed))
    return out


def parse_bounds(text: str | None) -> dict:
    """"height_m=60:150,oblique_tilt_deg=10:45" -> {name: (lo, hi)}."""
    out = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        key, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            lo_f, hi_f = float(lo), float(hi)
        except ValueError:
            lo_f = hi_f = math.nan
        if not sep or not sep2 or not (lo_f < hi_f):
            raise ValueError(f"--bounds {item!r}: write NAME=LO:HI with LO < HI (e.g. height_m=60:150).")
        if key.strip() not in N.VARIABLES:
            raise ValueError(f"--bounds {key.strip()}: unknown variable; the variables are {sorted(N.VARIABLES)}.")
        out[key.strip()] = (lo_f, hi_f)
    return out


@dataclasses.dataclass
class Candidate:
    """One discrete choice: its network, bounds, compiled objective and search results."""

    label: str
    choice: dict
    net: N.Network
    lo: np.ndarray
    hi: np.ndarray
    notes: list
    value_and_grad: object = None
    value: object = None
    x0: np.ndarray | None = None
    f0: float | None = None
    x_opt: np.ndarray | None = None
    f_opt: float | None = None
    history: list = dataclasses.field(default_factory=list)
    evaluations: int = 0
    grid: dict | None = None
    search_s: float = 0.0
    grid_s: float = 0.0


def _bounds_for(net: N.Network, user: dict) -> tuple[np.ndarray, np.ndarray, list]:
    notes = []
    lo, hi = [], []
    for n in net.names:
        a, b = user.get(n, N.VARIABLES[n][1])
        if n == "height_m":
            fa, fb = N.height_bounds(net)
            if b <= fa or a >= fb:
                raise ValueError(f"infeasible --bounds height_m={a:g}:{b:g}: the plan's {net.num_images} "
                                 f"stations keep overlaps in [0, 0.95) only between {fa:.1f} and "
                                 f"{fb:.1f} m.")
            if a < fa or b > fb:
                notes.append(f"height_m limited to [{max(a, fa):.1f}, {min(b, fb):.1f}] m, where the "
                             "stations keep overlaps in [0, 0.95)")
            a, b = max(a, fa), min(b, fb)
        if n == "oblique_tilt_deg" and b >= 60:
            raise ValueError(f"infeasible --bounds oblique_tilt_deg={a:g}:{b:g}: tilts must stay below 60 deg.")
        lo.append(a)
        hi.append(b)
    return np.array(lo, float), np.array(hi, float), notes


def candidates(sc, vary, choices: dict, bounds: dict, max_images: int | None) -> tuple[list, list]:
    """(feasible candidates, skipped [(label, reason)]) for every combination of `choices`."""
    keys = list(choices)
    combos = list(itertools.product(*(choices[k] for k in keys))) if keys else [()]
    out, skipped = [], []
    for combo in combos:
        choice = dict(zip(keys, combo))
        label = ", ".join(f"{k}={v}" for k, v in choice.items()) or "as planned"
        design = sc.design.replace(**choice)
        s = sc.replace(design=design)
        names = tuple(n for n in vary if not (n == "oblique_tilt_deg" and not design.oblique_every)
                      and not (n == "second_height_m" and design.second_height_m is None))
        notes = []
        if len(names) < len(vary):
            notes.append(f"{', '.join(sorted(set(vary) - set(names)))} not varied: this choice has no "
                         "such images")
        net = N.build_network(s, names)
        N.check_datum(net)
        if max_images is not None and net.num_images > max_images:
            skipped.append((label, f"{net.num_images} images > --max-images {max_images}"))
            continue
        lo, hi, bnotes = _bounds_for(net, bounds)
        out.append(Candidate(label=label, choice=choice, net=net, lo=lo, hi=hi, notes=notes + bnotes))
    if not out:
        raise ValueError("infeasible constraints: every choice was ruled out ("
                         + "; ".join(f"{lab}: {why}" for lab, why in skipped) + ").")
    return out, skipped


def _compile(c: Candidate, objective: str) -> None:
    import jax

    net = c.net

    def f(x):
        return N.objective_value(objective, net, N.predict(net, x))

    c.value_and_grad = jax.jit(jax.value_and_grad(f))
    c.value = jax.jit(f)


def _check_dependence(c: Candidate, objective: str, g0: np.ndarray, f0: float) -> None:
    """ValueError when a varied variable does not move the objective at all."""
    for i, n in enumerate(c.net.names):
        if abs(g0[i]) * (c.hi[i] - c.lo[i]) <= 1e-9 * abs(f0):
            xs = [c.x0.copy(), c.x0.copy()]
            xs[0][i], xs[1][i] = c.lo[i], c.hi[i]
            vals = [float(c.value(x)) for x in xs]
            c.evaluations += 2
            if all(abs(v - f0) <= 1e-9 * abs(f0) for v in vals):
                raise ValueError(f"the objective {objective} does not depend on {n} in this plan "
                                 f"({c.label}): it is {f0:.6g} across [{c.lo[i]:g}, {c.hi[i]:g}]; drop it "
                                 "from --vary.")


def search(c: Candidate, objective: str, *, max_iter: int = 30, n_refine: int = 1) -> None:
    """L-BFGS-B from the best `n_refine` of the initial plan (clipped into the bounds) and the
    cell centres of a 3^d (d <= 2) or 2^d split of the box (one value + gradient each)."""
    from scipy.optimize import minimize

    net = c.net
    t0 = time.perf_counter()
    c.x0 = np.clip(net.x0, c.lo, c.hi)
    if not net.names:
        c.f0 = c.f_opt = float(c.value(c.x0))
        c.x_opt = c.x0
        c.evaluations = 1
        c.history = [(c.x0.tolist(), c.f0)]
        return
    span = c.hi - c.lo

    def fun(z):
        x = c.lo + z * span
        v, g = c.value_and_grad(x)
        v, g = float(v), np.asarray(g, float)
        c.evaluations += 1
        c.history.append((x.tolist(), v))
        if not np.isfinite(v):
            return 1e30, np.zeros_like(z)
        return v, g * span

    z0 = (c.x0 - c.lo) / span
    v0, g0 = fun(z0)
    if not np.isfinite(v0) or v0 >= 1e30:
        raise ValueError(f"the plan ({c.label}) is singular at its initial values: the reduced camera "
                         "system has no Cholesky factor (a camera or an intrinsic that no observation "
                         "determines, or no datum).")
    c.f0 = v0
    _check_dependence(c, objective, g0 / span, v0)
    cache = {tuple(z0): (v0, g0)}

    def cached(z):
        k = tuple(np.asarray(z, float))
        if k not in cache:
            cache[k] = fun(np.asarray(z, float))
        return cache[k]

    # the objective has ripples (a check point's ray count steps with the height): start from the
    # initial plan and the centres of a 3^d (d <= 2) or 2^d split of the box, refine the best
    levels = (1 / 6, 0.5, 5 / 6) if len(z0) <= 2 else (0.25, 0.75)
    starts = [z0] + [np.array(o, float) for o in itertools.product(levels, repeat=len(z0))][:16]
    scored = sorted(starts, key=lambda z: cached(z)[0])
    c.num_starts = len(c.history)  # history[:num_starts]: the start points, one evaluation each
    c.lbfgs = []
    for z in scored[:n_refine]:
        res = minimize(cached, z, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * len(z0),
                       options={"maxiter": max_iter, "ftol": 1e-5, "gtol": 1e-6})
        c.lbfgs.append({"start": dict(zip(net.names, (c.lo + z * span).tolist())),
                        "message": str(res.message), "iterations": int(res.nit), "success": bool(res.success)})
    best = min(c.history, key=lambda h: h[1])
    c.x_opt, c.f_opt = np.array(best[0]), float(best[1])
    c.search_s = time.perf_counter() - t0


def grid_baseline(c: Candidate, points: int) -> None:
    """Brute force: the objective on a points^d grid between the bounds."""
    t0 = time.perf_counter()
    if not c.net.names:
        c.grid = {"best_value": c.f_opt, "best_params": {}, "evaluations": 0, "points_per_variable": 0}
        return
    axes = [np.linspace(a, b, points) for a, b in zip(c.lo, c.hi)]
    best_v, best_x, vals = math.inf, None, []
    for x in itertools.product(*axes):
        v = float(c.value(np.array(x)))
        vals.append(v)
        if np.isfinite(v) and v < best_v:
            best_v, best_x = v, np.array(x)
    c.grid = {"best_value": best_v, "best_params": dict(zip(c.net.names, best_x.tolist())),
              "evaluations": len(vals), "points_per_variable": points,
              "axes": [a.tolist() for a in axes], "values": vals}
    c.grid_s = time.perf_counter() - t0


def default_grid_points(d: int) -> int:
    """Grid points per variable: 41 in 1-D, about 256 evaluations in all above (16 x 16 in 2-D)."""
    return 41 if d == 1 else max(3, int(round(256 ** (1 / d)))) if d else 0


def monte_carlo(c: Candidate, x, trials: int, progress=None) -> dict:
    """Fly the designed plan in the simulator (`trials` noise draws) and compare."""
    from ..sim.block import flight_plan
    from ..sim.dome import run_scenario

    net = c.net
    design = N.design_for(net, x)
    centres, _, _ = flight_plan(design.replace(jitter_position_m=0.0, jitter_attitude_deg=0.0))
    if len(centres) != net.num_images or np.abs(centres[:, :2] - net.station_xy).max() > 1e-6:
        raise ValueError(f"the designed plan ({c.label}) cannot be written as a scenario that flies "
                         f"the same stations ({len(centres)} vs {net.num_images} images); vary fewer "
                         "heights (a second grid or cross strips with height_m).")
    sc = net.scenario.replace(design=design, trials=trials, mc_method="loop", name="designed",
                              description=f"designed by jaxcal design ({c.label})")
    res = run_scenario(sc, progress=progress)
    met = res.metrics
    return {"scenario": sc, "trials": trials, "z_rmse_m": float(met["z_rmse_m"]),
            "xy_rmse_m": float(met["xy_rmse_m"]),
            "posterior_z_sigma_m": met.get("z_sigma_posterior_m"), "num_images": met["num_images"],
            "dome_amplitude_m": met["dome_amplitude_m"], "dome_shape": met["dome_shape"]}


def design_network(config, *, scenario: str | None = None, objective: str = "z_sigma_rms",
                   vary=("oblique_tilt_deg", "height_m"), bounds: str | None = None,
                   choices=None, max_images: int | None = None, grid_points: int | None = None,
                   trials: int = 32, progress=None, out=None, overwrite: bool = False) -> dict:
    """Design a block from the scenario file `config` (see module); with `out`, write
    design.json, design.toml, report.md and the plots. Returns design.json's dict.
    Raises ValueError for bad input (what, where, how to fix)."""
    from ..sim.config import load_suite

    say = progress or (lambda m: None)
    suite = load_suite(config)
    if not suite.scenarios:
        raise ValueError(f"{config}: no [[scenario]] table to design from (dome_law entries are not plans).")
    names = [s.name for s in suite.scenarios]
    if scenario is None:
        sc = suite.scenarios[0]
    elif scenario in names:
        sc = suite.scenarios[names.index(scenario)]
    else:
        raise ValueError(f"--scenario {scenario!r} is not in {config}; its scenarios are {names}.")
    vary = tuple(v.strip() for v in vary if v.strip())
    if not vary:
        raise ValueError("--vary names no variable; e.g. --vary oblique_tilt_deg,height_m.")
    if trials < 0 or trials == 1:
        raise ValueError(f"--trials must be 0 (no Monte Carlo) or >= 2, got {trials}.")
    if grid_points is not None and grid_points < 2:
        raise ValueError(f"--grid must be >= 2 points per variable, got {grid_points}.")
    choices = dict(parse_choices(choices) if not isinstance(choices, dict) else choices)
    auto_notes = []
    if "oblique_tilt_deg" in vary and not sc.design.oblique_every and "oblique_every" not in choices:
        # a nadir plan asked to vary the oblique tilt: put obliques on the table as a choice
        choices["oblique_every"] = (0, 4)
        auto_notes.append("the plan has no oblique images, so oblique_every = 4 (an oblique at every "
                          "4th station) was added as a choice beside the nadir plan, for "
                          "oblique_tilt_deg to vary")
    user_bounds = parse_bounds(bounds) if not isinstance(bounds, dict) else bounds
    bad = sorted(set(user_bounds) - set(vary))
    if bad:
        raise ValueError(f"--bounds {', '.join(bad)}: not varied (--vary {','.join(vary)}).")
    # the scenario as written is the "initial" plan; unknown variable names fail here
    initial_net = N.build_network(sc, tuple(n for n in vary if n in N.VARIABLES and
                                            not (n == "oblique_tilt_deg" and not sc.design.oblique_every)
                                            and not (n == "second_height_m" and sc.design.second_height_m is None)))
    N.check_objective(objective, initial_net)
    N.check_datum(initial_net)
    if not choices:
        N.build_network(sc, vary)  # the precise "does not depend" message for a plan without choices
    cands, skipped = candidates(sc, vary, choices, user_bounds, max_images)
    for c in cands:
        N.check_objective(objective, c.net)
    t_start = time.perf_counter()
    import jax

    f_init = float(jax.jit(lambda x: N.objective_value(objective, initial_net, N.predict(initial_net, x)))(
        initial_net.x0))
    grid_pts = grid_points
    for c in cands:
        say(f"{c.label}: {c.net.num_images} images; compiling the predicted covariance and its gradient")
        _compile(c, objective)
        search(c, objective)
        say(f"  gradient search: {objective} {_fmt(objective, c.f0)} -> {_fmt(objective, c.f_opt)} in "
            f"{c.evaluations} evaluations ({c.search_s:.1f} s)")
        gp = grid_pts or default_grid_points(len(c.net.names))
        grid_baseline(c, gp)
        if c.net.names:
            say(f"  grid baseline: best {_fmt(objective, c.grid['best_value'])} in {c.grid['evaluations']} "
                f"evaluations ({c.grid_s:.1f} s)")
    best = min(cands, key=lambda c: c.f_opt)
    mc = None
    if trials:
        say(f"Monte Carlo of the designed plan ({best.label}): {trials} trials")
        mc = monte_carlo(best, best.x_opt, trials, progress=say)
    result = _result(objective, sc, initial_net, f_init, cands, best, skipped, mc, time.perf_counter() - t_start)
    result["notes"] = auto_notes
    if out is not None:
        from .._fileio import OutputFolder, atomic_write_json, atomic_write_text
        from ..sim.config import scenario_toml
        from .network_plots import write_plots

        final_sc = mc["scenario"] if mc else best.net.scenario.replace(
            design=N.design_for(best.net, best.x_opt), name="designed")
        with OutputFolder(out, overwrite) as tmp:
            atomic_write_json(tmp / "design.json", result)
            atomic_write_text(tmp / "design.toml", scenario_toml(
                final_sc, title=f"designed plan: {objective} {result['optimised']['value']:.4g}",
                comment=f"Written by `jaxcal design` from {Path(config).name} (scenario {sc.name!r}).\n"
                        "Run it with: jaxcal simulate --config design.toml --out DIR"))
            atomic_write_text(tmp / "report.md", report_markdown(result))
            write_plots(tmp, result, initial_net, best)
    return result


def _fmt(objective: str, v: float) -> str:
    return f"{1000 * v:.2f} mm" if objective in N.OBJECTIVES else f"{v:.4g}"


def _params(net: N.Network, x) -> dict:
    return {n: float(v) for n, v in zip(net.names, x)}


def _check_sigma_map(net, x) -> list:
    import jax

    cov = np.asarray(jax.jit(lambda x: N.predict(net, x)["check_cov"])(x))
    return np.sqrt(cov[:, 2, 2]).tolist()


def _result(objective, sc, initial_net, f_init, cands, best, skipped, mc, elapsed) -> dict:
    grid_best = min(cands, key=lambda c: c.grid["best_value"])
    evals = sum(c.evaluations for c in cands)
    grid_evals = sum(c.grid["evaluations"] for c in cands)
    out = {
        "objective": objective,
        "objective_unit": "m" if objective in N.OBJECTIVES else "parameter unit",
        "scenario": sc.name,
        "vary": list(dict.fromkeys(n for c in cands for n in c.net.names)),
        "initial": {"params": _params(initial_net, initial_net.x0), "value": f_init,
                    "num_images": initial_net.num_images,
                    "choice": {k: getattr(sc.design, k) for k in (cands[0].choice or {})}},
        "optimised": {"params": _params(best.net, best.x_opt), "value": best.f_opt, "choice": best.choice,
                      "label": best.label, "num_images": best.net.num_images,
                      "design": {"forward_overlap": N.design_for(best.net, best.x_opt).forward_overlap,
                                 "side_overlap": N.design_for(best.net, best.x_opt).side_overlap}},
        "evaluations": evals,
        "grid_baseline": {"best_value": grid_best.grid["best_value"], "evaluations": grid_evals,
                          "best_params": grid_best.grid["best_params"], "best_label": grid_best.label},
        "improvement_factor": f_init / best.f_opt,
        "gradient_vs_grid": best.f_opt / grid_best.grid["best_value"] - 1.0,
        "evaluation_ratio": grid_evals / evals if evals else None,
        "choices": [{"label": c.label, "choice": c.choice, "num_images": c.net.num_images,
                     "varied": list(c.net.names), "bounds": {n: [float(a), float(b)] for n, a, b in
                                                              zip(c.net.names, c.lo, c.hi)},
                     "initial": {"params": _params(c.net, c.x0), "value": c.f0},
                     "optimised": {"params": _params(c.net, c.x_opt), "value": c.f_opt},
                     "evaluations": c.evaluations, "search_s": c.search_s,
                     "lbfgs": getattr(c, "lbfgs", []), "num_starts": getattr(c, "num_starts", 1),
                     "grid": {k: v for k, v in c.grid.items()}, "grid_s": c.grid_s, "notes": c.notes,
                     "history": [{"params": dict(zip(c.net.names, h[0])), "value": h[1]} for h in c.history]}
                    for c in cands],
        "skipped": [{"label": lab, "reason": why} for lab, why in skipped],
        "check_sigma_z_m": {"initial": _check_sigma_map(initial_net, initial_net.x0),
                            "optimised": _check_sigma_map(best.net, best.x_opt)},
        "time_s": elapsed,
        "montecarlo": None,
    }
    if mc is not None:
        pred_z = float(np.sqrt(np.mean(np.square(out["check_sigma_z_m"]["optimised"]))))
        ratio = mc["z_rmse_m"] / pred_z
        out["montecarlo"] = {"trials": mc["trials"], "z_rmse_m": mc["z_rmse_m"], "predicted_z_sigma_m": pred_z,
                             "ratio": ratio, "within_20pct": bool(abs(ratio - 1) <= 0.2),
                             "xy_rmse_m": mc["xy_rmse_m"], "posterior_z_sigma_m": mc["posterior_z_sigma_m"],
                             "num_images": mc["num_images"], "dome_amplitude_m": mc["dome_amplitude_m"],
                             "dome_shape": mc["dome_shape"]}
    return out


def report_markdown(r: dict) -> str:
    """report.md of a design.json dict: every sentence from the numbers beside it."""
    mm = 1000.0
    unit_mm = r["objective_unit"] == "m"

    def fmt(v):
        return f"{mm * v:.2f} mm" if unit_mm else f"{v:.4g}"

    lines = [f"# Network design: {r['objective']}", "",
             f"Scenario `{r['scenario']}`, varied: {', '.join(r['vary']) or 'nothing'}.", "",
             "| plan | choice | images | " + " | ".join(r["vary"]) + f" | {r['objective']} |",
             "|---|---|---|" + "---|" * len(r["vary"]) + "---|"]
    ini, opt = r["initial"], r["optimised"]
    row = lambda name, ch, n, p, v: (f"| {name} | {ch} | {n} | "  # noqa: E731
                                     + " | ".join(f"{p[k]:.2f}" if k in p else "-" for k in r["vary"])
                                     + f" | {fmt(v)} |")
    lines.append(row("initial", "as planned", ini["num_images"], ini["params"], ini["value"]))
    for c in r["choices"]:
        lines.append(row("optimum", c["label"], c["num_images"], c["optimised"]["params"], c["optimised"]["value"]))
    lines += ["", f"The designed plan ({opt['label']}, {opt['num_images']} images) predicts "
                  f"{r['objective']} = {fmt(opt['value'])}, {r['improvement_factor']:.2f}x "
                  f"{'lower' if r['improvement_factor'] >= 1 else 'higher'} than the initial plan's "
                  f"{fmt(ini['value'])}."]
    if "design" in opt:
        lines.append(f"The stations stay where they were; at the designed height(s) the overlaps are "
                     f"{opt['design']['forward_overlap']:.2f} forward and {opt['design']['side_overlap']:.2f} side.")
    g = r["grid_baseline"]
    gap = r["gradient_vs_grid"]
    if g["evaluations"]:
        verdict = ("reaches" if gap <= 0.02 else "does not reach")
        lines += ["", f"Grid baseline: best {fmt(g['best_value'])} ({g['best_label']}) in {g['evaluations']} "
                      f"evaluations; the gradient search {verdict} it within 2 % ({100 * gap:+.2f} %) with "
                      f"{r['evaluations']} evaluations (value and gradient), "
                      f"{r['evaluation_ratio']:.1f}x fewer."]
    for n in r.get("notes", []):
        lines.append(f"- {n}.")
    for c in r["choices"]:
        for n in c["notes"]:
            lines.append(f"- {c['label']}: {n}.")
    for s in r["skipped"]:
        lines.append(f"- skipped {s['label']}: {s['reason']}.")
    mc = r["montecarlo"]
    if mc:
        ok = "within" if mc["within_20pct"] else "outside"
        lines += ["", f"Monte Carlo ({mc['trials']} simulated flights of the designed plan, self-calibrating "
                      f"adjustment): check-point Z RMSE {mm * mc['z_rmse_m']:.2f} mm vs predicted Z sigma "
                      f"{mm * mc['predicted_z_sigma_m']:.2f} mm, ratio {mc['ratio']:.2f} ({ok} 20 %)."]
        if mc["dome_shape"] != "not significant":
            lines.append(f"The simulated flights show a significant {mc['dome_shape']} of "
                         f"{mm * mc['dome_amplitude_m']:+.1f} mm (mean over trials).")
        else:
            lines.append("The simulated flights show no significant dome.")
    else:
        lines += ["", "No Monte Carlo check was run (--trials 0)."]
    lines += ["", "Plots: plan.png (stations, footprints, GCPs before/after), history.png (objective "
                  "per evaluation and the grid), sigma_map.png (predicted Z sigma at the check points)."]
    return "\n".join(lines) + "\n"
