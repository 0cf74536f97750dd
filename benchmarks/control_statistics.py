"""Monte Carlo of the control statistics (`jaxcal.block.estimation.adjust_estimated`) on
synthetic blocks whose truth is known (`jaxcal.sim.control_block.make_control_block`).

`python -m benchmarks.control_statistics [--trials N] [--quick] [--label L] [--out-dir DIR]`
(or `python -m benchmarks --only control_statistics`). Results go to
benchmarks/results/control-statistics-<label>.json (label default "full" / "quick"), a
Markdown table of every target (measured, target, pass) to stdout.

Blocks: the small design of jaxcal.sim.control_block (18 nadir images) with 16 GCPs and 4
check points (so the GCP groups have enough redundancy to be estimated), tie points at 1 px,
GNSS camera positions with sigma_z = 1.5 sigma_xy (the simulator's default) unless said
otherwise. Each trial draws a new seed; the geometry is the same for all, so one compiled
solver serves a part.

1. Variance components: per configuration (marker px, GCP XY m, GCP Z m, position XY m) of
   `CONFIGS` (--quick: the middle one), `--trials` blocks adjusted with a priori sigmas that
   are deliberately wrong (markers 1 px, GCPs 0.05 / 0.1 m, positions 5 / 10 m), snooping
   off. Per group: the mean over trials of sigma_estimated / the simulated sigma; target
   0.85-1.15. Undetermined groups are counted, not averaged; the mean redundancy of each
   group and the trials whose variance components hit their iteration cap are recorded.
2. Posterior sigma of the check points, from the same runs: the check points enter as tie
   points with their markers and no coordinate prior (infinite sigma, role "gcp"), so
   `point_covariance` gives their predicted covariance (after the variance components,
   times the solver's sigma0^2); per axis the RMS of the predicted sigmas over trials and
   points against the RMS of (adjusted - true) (the true coordinates, not the surveyed ones);
   target ratio 0.8-1.2; with a 95 % interval from resampling whole trials (a trial's check
   points share its datum error, so they are not independent samples). Beside it, the same
   without the solver's sigma0^2 (the covariance at the estimated components, variance
   factor 1); adjust_estimated sets the solver's sigma0^2 from the groups' square sums, so the
   two agree.
3. Data snooping (alpha 0.001, `--alpha`): `--trials` blocks with one 8-sigma blunder in a
   random marker observation of a random GCP (accuracy "estimate", the wrong a priori
   sigmas of part 1) and `--trials` with one in a random coordinate of a random GCP
   (accuracy "file", a priori = the simulated sigmas), the middle configuration, check
   points as checks. Detection: the
   blundered marker (point and image) or coordinate (point and axis) is among the
   rejections; target >= 95 %. False rejections: share of the good GCPs (all but the
   blundered one, over all trials of both kinds) with any rejection; target <= 2 %. Beside
   it, the share that alpha alone gives a point with independent tests (one 2-D test per
   marker observation, 3 coordinates, one round).
4. LM steps on bad control: GCPs surveyed at 2 m XY / 3 m Z while the file claims 0.05 m,
   no GNSS, markers 1 px. Largest LM step count of any single solve of adjust_estimated
   (estimate, snooping on) and their total, target <= 60, against the old behaviour: one
   `run_block` with Cauchy 2 px on every observation (the earlier default: markers included, i.e.
   obs_robust None, and the file's sigmas); also run_block with the markers outside the
   robust loss (the current prepare_block).

Each part's wall time is recorded (its first trial includes compilation).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
NUM_GCP, NUM_CHECK = 16, 4
TIE_PX = 1.0
#: (marker px, GCP XY m, GCP Z m, position XY m); position Z = 1.5 x XY
CONFIGS = ((0.5, 0.02, 0.05, 0.03), (1.5, 0.3, 0.5, 1.0), (3.0, 2.0, 3.0, 5.0))
QUICK_CONFIG = 1
#: the wrong a priori sigmas of parts 1-3 (estimate): markers px, GCP XY / Z m, positions XY / Z m
PRIOR_MARKER_PX, PRIOR_GCP, PRIOR_POSITION = 1.0, (0.05, 0.1), (5.0, 10.0)
BLUNDER_SIGMA = 8.0
ALPHA = 0.001
BAD_GCP = (2.0, 3.0)  # part 4: survey sigma XY, Z (m)
BAD_FILE_SIGMA = 0.05  # part 4: what the file claims (m, every axis)
TARGETS = {"vce_ratio": (0.85, 1.15), "check_sigma_ratio": (0.8, 1.2), "detection": 0.95,
           "false_rejection": 0.02, "max_lm_steps": 60}
GROUP_TRUTH_KEYS = {"tie": "tie_px", "marker": "marker_px", "gcp_xy": "gcp_xy_m",
                    "gcp_z": "gcp_z_m", "position_xy": "position_xy_m",
                    "position_z": "position_z_m"}


def _block(seed, cfg, blunder=None, positions=True):
    from jaxcal.sim.control_block import make_control_block

    m, gxy, gz, pxy = cfg
    pos = dict(position_sigma_xy_m=pxy, position_sigma_z_m=1.5 * pxy) if positions else {}
    return make_control_block(seed=int(seed), tie_sigma_px=TIE_PX, marker_sigma_px=m,
                              gcp_sigma_xy_m=gxy, gcp_sigma_z_m=gz, num_gcp=NUM_GCP,
                              num_check=NUM_CHECK, blunder=blunder, small=True, **pos)


def _prep(cb, *, wrong_priors: bool, checks_as_ties: bool = False):
    """The prepared block; wrong_priors: the a priori sigmas of PRIOR_*; checks_as_ties: the
    check points enter with their markers and no coordinate prior."""
    from jaxcal.block.adjust import prepare_block

    marker = PRIOR_MARKER_PX if wrong_priors else cb.sigmas["marker_px"]
    prep = prepare_block(cb.problem, cb.control, None, marker_sigma_px=marker)
    sigma, roles, init = prep.sigma.copy(), dict(prep.default_roles), prep.initial
    if wrong_priors:
        sigma[:] = [PRIOR_GCP[0], PRIOR_GCP[0], PRIOR_GCP[1]]
        if init.position_prior_sigma is not None:
            sxy, sz = PRIOR_POSITION
            init = init.replace(position_prior_sigma=np.tile([sxy, sxy, sz], (init.num_images, 1)))
    if checks_as_ties:
        for j, n in enumerate(prep.names):
            if roles[n] == "check":
                sigma[j] = np.inf
                roles[n] = "gcp"
    return dataclasses.replace(prep, sigma=sigma, default_roles=roles, initial=init, problem=init)


def part_variance(cfgs, trials, seed0, log):
    """Parts 1 and 2 (module docstring)."""
    from jaxcal.block.estimation import MAX_VCE_ITERATIONS, adjust_estimated

    out = []
    for ci, cfg in cfgs:
        t0 = time.perf_counter()
        ratios = {g: [] for g in GROUP_TRUTH_KEYS}
        redundancy = {g: [] for g in GROUP_TRUTH_KEYS}
        rows_of = {g: 0 for g in GROUP_TRUTH_KEYS}
        undetermined = {g: 0 for g in GROUP_TRUTH_KEYS}
        var_pred, var_pred_unscaled, err, steps = [], [], [], []
        for t in range(trials):
            cb = _block(seed0 + 1000 * ci + t, cfg)
            prep = _prep(cb, wrong_priors=True, checks_as_ties=True)
            est = adjust_estimated(prep, snooping=False)
            steps.append(est.steps)
            for c in est.components:
                if c.group not in ratios:
                    continue
                redundancy[c.group].append(c.redundancy)
                rows_of[c.group] = c.rows
                if c.determined:
                    ratios[c.group].append(c.sigma_estimated / cb.sigmas[GROUP_TRUTH_KEYS[c.group]])
                else:
                    undetermined[c.group] += 1
            chk = np.flatnonzero(cb.control.is_check)
            idx = prep.point_index[chk]
            res = est.run.result
            cov = res.point_covariance(idx)
            s0 = float(res._cov["sigma0_sq"])
            var_pred.append(np.diagonal(cov, axis1=1, axis2=2))
            var_pred_unscaled.append(np.diagonal(cov, axis1=1, axis2=2) / s0)
            err.append(np.asarray(res.problem.points)[idx] - cb.truth["control_xyz"][chk])
        wall = time.perf_counter() - t0
        vp, vu, e = (np.concatenate(a) for a in (var_pred, var_pred_unscaled, err))
        pred = np.sqrt(vp.mean(0))
        real = np.sqrt((e ** 2).mean(0))
        lo, hi = _bootstrap_ratio(np.asarray(var_pred), np.asarray(err), seed0 + ci)
        lo_u, hi_u = _bootstrap_ratio(np.asarray(var_pred_unscaled), np.asarray(err), seed0 + ci)
        pred_u = np.sqrt(vu.mean(0))
        row = {"config": dict(zip(("marker_px", "gcp_xy_m", "gcp_z_m", "position_xy_m"), cfg),
                              position_z_m=1.5 * cfg[3], tie_px=TIE_PX),
               "trials": trials, "wall_s": wall,
               "vce": {g: {"mean_ratio": float(np.mean(r)) if r else None,
                           "sd_ratio": float(np.std(r, ddof=1)) if len(r) > 1 else None,
                           "determined": len(r), "undetermined": undetermined[g],
                           "mean_redundancy": (float(np.mean(redundancy[g])) if redundancy[g]
                                               else None),
                           "rows": rows_of[g],
                           "ratios": [float(x) for x in r]} for g, r in ratios.items()},
               "check": {"n": int(len(e)),
                         "predicted_sigma_m": pred.tolist(),
                         "predicted_sigma_unscaled_m": pred_u.tolist(),
                         "realised_rms_m": real.tolist(),
                         "ratio_predicted_over_realised": (pred / real).tolist(),
                         "ratio_ci95_by_trial_bootstrap": [lo.tolist(), hi.tolist()],
                         "ratio_unscaled_over_realised": (pred_u / real).tolist(),
                         "ratio_unscaled_ci95_by_trial_bootstrap": [lo_u.tolist(), hi_u.tolist()]},
               "vce_iteration_cap_reached": int(sum(len(s) >= 1 + MAX_VCE_ITERATIONS
                                                    for s in steps)),
               "lm_steps": steps}
        out.append(row)
        log(f"[vce] config {cfg}: " + ", ".join(
            f"{g} {v['mean_ratio']:.3f}" for g, v in row["vce"].items()
            if v["mean_ratio"] is not None)
            + f"; check sigma ratio {np.round(pred / real, 3).tolist()} ({wall:.0f} s)")
    return out


def _bootstrap_ratio(var_pred, err, seed, n=2000):
    """95 % interval (lo (3,), hi (3,)) of the predicted / realised ratio per axis, resampling
    whole trials (the check points of one trial share its datum error). var_pred, err:
    (trials, checks, 3)."""
    rng = np.random.default_rng([seed, 2])
    k = rng.integers(len(err), size=(n, len(err)))
    vp = var_pred[k].reshape(n, -1, 3).mean(1)
    e2 = (err[k] ** 2).reshape(n, -1, 3).mean(1)
    q = np.sqrt(vp / e2)
    return np.percentile(q, 2.5, axis=0), np.percentile(q, 97.5, axis=0)


def part_snooping(cfg, trials, seed0, log, alpha=ALPHA):
    """Part 3 (module docstring)."""
    from jaxcal.block.estimation import adjust_estimated

    views = np.bincount(_block(seed0, cfg).control.obs_point, minlength=NUM_GCP + NUM_CHECK)
    rng = np.random.default_rng([seed0, 3])
    out = {}
    for kind in ("marker", "gcp"):
        t0 = time.perf_counter()
        rows = []
        for t in range(trials):
            p = int(rng.integers(NUM_GCP))
            if kind == "marker":
                bl = {"kind": "marker", "point": p, "obs": int(rng.integers(views[p])),
                      "size_sigma": BLUNDER_SIGMA}
            else:
                bl = {"kind": "gcp", "point": p, "axis": int(rng.integers(3)),
                      "size_sigma": BLUNDER_SIGMA}
            cb = _block(seed0 + (20000 if kind == "marker" else 30000) + t, cfg, blunder=bl)
            prep = _prep(cb, wrong_priors=(kind == "marker"))
            est = adjust_estimated(prep, accuracy="estimate" if kind == "marker" else "file",
                                   snooping=True, alpha=alpha)
            b = cb.blunder
            if kind == "marker":
                hit = any(r.kind == "marker" and r.point == b["name"] and r.image == b["image"]
                          for r in est.rejections)
            else:
                hit = any(r.kind == "gcp" and r.point == b["name"] and r.axis == "XYZ"[b["axis"]]
                          for r in est.rejections)
            good = [n for n, role in prep.default_roles.items() if role == "gcp" and n != b["name"]]
            false = sorted({r.point for r in est.rejections if r.point in good})
            rows.append({"seed": seed0 + (20000 if kind == "marker" else 30000) + t,
                         "blunder": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                     for k, v in b.items()},
                         "detected": bool(hit), "false_points": false, "good_points": len(good),
                         "rejections": [r.to_json() for r in est.rejections],
                         "lm_steps": est.steps})
        wall = time.perf_counter() - t0
        det = float(np.mean([r["detected"] for r in rows]))
        out[kind] = {"trials": trials, "wall_s": wall,
                     "accuracy": "estimate" if kind == "marker" else "file",
                     "detection_rate": det,
                     "false_points": int(sum(len(r["false_points"]) for r in rows)),
                     "good_points": int(sum(r["good_points"] for r in rows)), "runs": rows}
        log(f"[snooping] {kind}: detected {det:.0%}, false {out[kind]['false_points']}/"
            f"{out[kind]['good_points']} ({wall:.0f} s)")
    fp = out["marker"]["false_points"] + out["gcp"]["false_points"]
    gp = out["marker"]["good_points"] + out["gcp"]["good_points"]
    out["false_rejection_rate"] = fp / gp if gp else float("nan")
    # what alpha alone gives a good GCP: one round of independent tests, one (2-D) per
    # marker observation and 3 coordinates (snooping repeats the tests after each rejection,
    # so this is a floor)
    per_point = 1.0 * (views[:NUM_GCP].mean()) + 3.0
    out["nominal_false_rate_per_point"] = float(1.0 - (1.0 - alpha) ** per_point)
    out["tests_per_point"] = float(per_point)
    out["alpha"] = alpha
    return out


def part_lm_steps(trials, seed0, log):
    """Part 4 (module docstring)."""
    from jaxcal.block.adjust import block_options, run_block
    from jaxcal.block.estimation import adjust_estimated

    t0 = time.perf_counter()
    rows = []
    for t in range(trials):
        cb = _block(seed0 + 40000 + t, (1.0, BAD_GCP[0], BAD_GCP[1], None), positions=False)
        prep = _prep(cb, wrong_priors=False)
        prep = dataclasses.replace(prep, sigma=np.full_like(prep.sigma, BAD_FILE_SIGMA))
        t1 = time.perf_counter()
        est = adjust_estimated(prep)
        t2 = time.perf_counter()
        old_prep = dataclasses.replace(prep, initial=prep.initial.replace(obs_robust=None))
        old = run_block(old_prep, options=block_options(loss="cauchy", loss_scale_px=2.0))
        t3 = time.perf_counter()
        cur = run_block(prep, options=block_options())
        t4 = time.perf_counter()
        rows.append({"seed": seed0 + 40000 + t, "estimated_steps": est.steps,
                     "estimated_max": max(est.steps), "estimated_total": int(sum(est.steps)),
                     "rejections": len(est.rejections),
                     "old_steps": int(old.result.summary.iterations),
                     "old_termination": str(old.result.summary.termination),
                     "markers_outside_loss_steps": int(cur.result.summary.iterations),
                     "markers_outside_loss_termination": str(cur.result.summary.termination),
                     "wall_s": {"estimated": t2 - t1, "old": t3 - t2,
                                "markers_outside_loss": t4 - t3}})
        log(f"[lm] seed {rows[-1]['seed']}: estimated {est.steps}, old {rows[-1]['old_steps']} "
            f"({rows[-1]['old_termination']}), markers outside the loss "
            f"{rows[-1]['markers_outside_loss_steps']} ("
            + ", ".join(f"{k} {v:.1f} s" for k, v in rows[-1]["wall_s"].items()) + ")")
    wall = time.perf_counter() - t0
    return {"trials": trials, "wall_s": wall, "gcp_survey_sigma_m": list(BAD_GCP),
            "file_sigma_m": BAD_FILE_SIGMA,
            "max_single_solve": max(r["estimated_max"] for r in rows),
            "max_total": max(r["estimated_total"] for r in rows),
            "max_old": max(r["old_steps"] for r in rows),
            "max_markers_outside_loss": max(r["markers_outside_loss_steps"] for r in rows),
            "runs": rows}


def _within(x, lo_hi):
    return x is not None and lo_hi[0] <= x <= lo_hi[1]


def summary_rows(vce, snoop, lm):
    """[(measurement, measured, target text, passed)] of every target."""
    rows = []
    for r in vce:
        c = r["config"]
        tag = (f"{c['marker_px']:g} px / {c['gcp_xy_m']:g}, {c['gcp_z_m']:g} m / "
               f"{c['position_xy_m']:g} m")
        for g, v in r["vce"].items():
            m = v["mean_ratio"]
            txt = "undetermined" if m is None else f"{m:.3f}"
            if v["mean_redundancy"] is not None:
                txt += f" (redundancy {v['mean_redundancy']:.1f} of {v['rows']} rows"
                if v["undetermined"]:
                    txt += f"; {v['undetermined']} of {r['trials']} undetermined"
                txt += ")"
            rows.append((f"VCE {g} sigma/truth [{tag}]", txt, "0.85-1.15",
                         _within(m, TARGETS["vce_ratio"])))
        for a, ax in enumerate("XYZ"):
            q = r["check"]["ratio_predicted_over_realised"][a]
            rows.append((f"check {ax} predicted/realised [{tag}]",
                         f"{q:.3f} ({r['check']['predicted_sigma_m'][a]:.3g} / "
                         f"{r['check']['realised_rms_m'][a]:.3g} m; 95 % "
                         f"{r['check']['ratio_ci95_by_trial_bootstrap'][0][a]:.2f}-"
                         f"{r['check']['ratio_ci95_by_trial_bootstrap'][1][a]:.2f})", "0.8-1.2",
                         _within(q, TARGETS["check_sigma_ratio"])))
        for a, ax in enumerate("XYZ"):
            ch = r["check"]
            rows.append((f"check {ax} predicted (unscaled: variance factor 1)/realised [{tag}]",
                         f"{ch['ratio_unscaled_over_realised'][a]:.3f} (95 % "
                         f"{ch['ratio_unscaled_ci95_by_trial_bootstrap'][0][a]:.2f}-"
                         f"{ch['ratio_unscaled_ci95_by_trial_bootstrap'][1][a]:.2f})", "-", None))
    for kind in ("marker", "gcp"):
        d = snoop[kind]["detection_rate"]
        rows.append((f"snooping: {kind} blunder detected ({snoop[kind]['trials']} trials)",
                     f"{d:.1%}", ">= 95 %", d >= TARGETS["detection"]))
    f = snoop["false_rejection_rate"]
    fp = snoop["marker"]["false_points"] + snoop["gcp"]["false_points"]
    gp = snoop["marker"]["good_points"] + snoop["gcp"]["good_points"]
    rows.append(("snooping: good GCPs with a rejection",
                 f"{f:.2%} ({fp}/{gp}; alpha {snoop['alpha']:g} alone: "
                 f"{snoop['nominal_false_rate_per_point']:.1%})", "<= 2 %",
                 f <= TARGETS["false_rejection"]))
    rows.append(("LM steps, largest single solve (bad control)", str(lm["max_single_solve"]),
                 "<= 60", lm["max_single_solve"] <= TARGETS["max_lm_steps"]))
    rows.append(("LM steps, total of adjust_estimated (largest)", str(lm["max_total"]), "-", None))
    rows.append(("LM steps, old run_block (Cauchy on all, file sigmas)", str(lm["max_old"]),
                 "-", None))
    rows.append(("LM steps, run_block with markers outside the loss",
                 str(lm["max_markers_outside_loss"]), "-", None))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.control_statistics")
    ap.add_argument("--trials", type=int, default=20,
                    help="trials per configuration and per blunder kind")
    ap.add_argument("--quick", action="store_true",
                    help="one configuration, at most 3 trials per part")
    ap.add_argument("--label", default=None, help="results file name suffix (default full/quick)")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--alpha", type=float, default=ALPHA, help="significance of each snooping test")
    ap.add_argument("--out-dir", default=None,
                    help="folder of the results JSON (default benchmarks/results)")
    args, _ = ap.parse_known_args(argv)
    if args.trials < 1:
        ap.error("--trials must be >= 1")

    import jax
    import jaxlib

    from jaxcal.runtime.x64 import cpu_sync_dispatch

    jax.config.update("jax_enable_x64", True)
    # as the jaxcal CLI dispatches; no persistent compilation cache, so every run compiles
    cpu_sync_dispatch()

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    trials = min(args.trials, 3) if args.quick else args.trials
    cfgs = [(QUICK_CONFIG, CONFIGS[QUICK_CONFIG])] if args.quick else list(enumerate(CONFIGS))
    lm_trials = min(trials, 2 if args.quick else 5)
    t_all = time.perf_counter()
    load0 = os.getloadavg()
    vce = part_variance(cfgs, trials, args.seed, log)
    snoop = part_snooping(CONFIGS[QUICK_CONFIG], trials, args.seed, log, args.alpha)
    lm = part_lm_steps(lm_trials, args.seed, log)
    wall = time.perf_counter() - t_all
    rows = summary_rows(vce, snoop, lm)

    cb = _block(args.seed, CONFIGS[QUICK_CONFIG])
    p = cb.problem
    label = args.label or ("quick" if args.quick else "full")
    n_pass = sum(1 for r in rows if r[3])
    n_target = sum(1 for r in rows if r[3] is not None)
    res = {
        "benchmark": "control_statistics",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": "python -m benchmarks.control_statistics " + " ".join(
            argv if argv is not None else sys.argv[1:]),
        "machine": platform.platform(), "host": platform.node(), "cpu_count": os.cpu_count(),
        "python": platform.python_version(), "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "dtype": "float64", "loadavg_start": load0, "quick": args.quick, "seed": args.seed,
        "block": {"design": "jaxcal.sim.control_block.SMALL_DESIGN", "n_img": p.num_images,
                  "n_pt": p.num_points + NUM_GCP + NUM_CHECK, "n_obs": p.num_observations
                  + len(cb.control.obs_point), "n_tie_obs": p.num_observations,
                  "n_marker_obs": len(cb.control.obs_point), "num_gcp": NUM_GCP,
                  "num_check": NUM_CHECK, "tie_px": TIE_PX},
        "a_priori_wrong": {"marker_px": PRIOR_MARKER_PX, "gcp_xy_m": PRIOR_GCP[0],
                           "gcp_z_m": PRIOR_GCP[1], "position_xy_m": PRIOR_POSITION[0],
                           "position_z_m": PRIOR_POSITION[1]},
        "blunder_size_sigma": BLUNDER_SIGMA, "alpha": args.alpha, "targets": TARGETS,
        "wall_s": {"total": wall, "variance_components_and_check": sum(r["wall_s"] for r in vce),
                   "snooping_marker": snoop["marker"]["wall_s"],
                   "snooping_gcp": snoop["gcp"]["wall_s"],
                   "lm_steps": lm["wall_s"]},
        "metrics": {
            **{f"vce_{g}_ratio_{i}": {"value": v["mean_ratio"], "unit": "1",
                                      "better": "closer to 1", "tolerance": 0.15}
               for i, r in enumerate(vce) for g, v in r["vce"].items()},
            **{f"check_{ax}_sigma_ratio_{i}": {
                "value": r["check"]["ratio_predicted_over_realised"][a], "unit": "1",
                "better": "closer to 1", "tolerance": 0.2}
               for i, r in enumerate(vce) for a, ax in enumerate("xyz")},
            "marker_detection_rate": {"value": snoop["marker"]["detection_rate"], "unit": "1",
                                      "better": "higher", "tolerance": 0.05},
            "gcp_detection_rate": {"value": snoop["gcp"]["detection_rate"], "unit": "1",
                                   "better": "higher", "tolerance": 0.05},
            "false_rejection_rate": {"value": snoop["false_rejection_rate"], "unit": "1",
                                     "better": "lower", "tolerance": 0.02},
            "max_lm_steps_single_solve": {"value": lm["max_single_solve"], "unit": "steps",
                                          "better": "lower", "tolerance": 0.5},
            "max_lm_steps_total": {"value": lm["max_total"], "unit": "steps", "better": "lower",
                                   "tolerance": 0.5},
            "old_lm_steps": {"value": lm["max_old"], "unit": "steps", "better": "lower",
                             "tolerance": 0.5},
            "total_wall_s": {"value": wall, "unit": "s", "better": "lower", "tolerance": 1.0},
        },
        "summary": [{"measurement": m, "measured": v, "target": t, "pass": ok}
                    for m, v, t, ok in rows],
        "targets_passed": n_pass, "targets_total": n_target,
        "variance_components": vce, "snooping": snoop, "lm_steps": lm,
    }
    out_dir = Path(args.out_dir) if args.out_dir else RESULTS
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"control-statistics-{label}.json"
    out.write_text(json.dumps(res, indent=2, default=str) + "\n")
    print("| measurement | measured | target | pass |")
    print("| --- | --- | --- | --- |")
    for m, v, t, ok in rows:
        print(f"| {m} | {v} | {t} | {'-' if ok is None else 'yes' if ok else 'NO'} |")
    print(f"\n{n_pass} of {n_target} targets met; {wall:.0f} s")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
