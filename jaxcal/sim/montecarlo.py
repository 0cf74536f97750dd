"""Monte Carlo over measurement/control noise: N trials of one scenario.

The block structure (observations, GCPs, priors) is fixed, only the noise changes, so every
trial has the same shapes. Three ways to solve them (`solve_trials`): "batched" (the default:
`ba.batched.solve_batch`, every trial on one shared linearisation and factorisation, which
is then paid once rather than per trial), "vmap" (`jax.vmap(ba.make_core(...))`: lock-step LM
solves, slower than a loop on a CPU) and "loop" (one `ba.solve` per trial).
"""

from __future__ import annotations

import time

import numpy as np

from .block import draw_noise, make_problem
from .checkpoints import checkpoint_triangulator, evaluate

_SUMMARY_KEYS = ("z_rmse_m", "xy_rmse_m", "x_rmse_m", "y_rmse_m", "z_mean_m", "dome_amplitude_m",
                 "dome_percent_of_height")


def final_state(out: dict) -> dict:
    """intrinsics, quat_wxyz, translation, points of a `ba.Core` output dict (batched or not)."""
    return {k: np.asarray(out[k]) for k in ("intrinsics", "quat_wxyz", "translation", "points")}


def trial_problems(block, sc, intr0, prior, n_trials: int):
    """The noisy problems of trials 0..n-1 (trial k uses noise seed [sc.seed, k])."""
    return [make_problem(block, sc.noise, draws=draw_noise(block, sc.noise, [sc.seed, k]),
                         intrinsics=intr0, intrinsic_prior=prior, gcp=sc.use_gcp)
            for k in range(n_trials)]


def make_core(problem, names, covariance: bool = False, loss: str = "trivial"):
    """`ba.make_core` for problems shaped like `problem` (Gauge.controlled())."""
    from .. import ba
    from ._solve import default_options, make_refine

    return ba.make_core(problem, make_refine(names), ba.Gauge.controlled(),
                        default_options(covariance=covariance, loss=loss))


def batch_values(core, problems):
    """(data, in_axes): the core inputs of all trials, batched (leading axis) only where
    they differ between trials (noise, initial values); index arrays stay unbatched."""
    return core.batch(problems)


def vmapped(core, in_axes):
    """jit(vmap(core)) over the batched keys of `in_axes`, compiled with the options of
    `solve`'s executables (`jaxcal.runtime.compile.compiler_options`)."""
    import jax

    from ..runtime.compile import compiler_options

    return jax.jit(jax.vmap(core, in_axes=(in_axes,)),
                   compiler_options=compiler_options(jax.default_backend()))


METHODS = ("batched", "vmap", "loop")


def solve_trials(problems, names, method: str = "batched", loss: str = "trivial"):
    """Final states (dict of (n, ...) arrays) of all problems. method "batched": one shared
    linearisation for all trials (`ba.batched.solve_batch`; a trial it cannot converge is
    solved by the core); "vmap": one compiled, vmapped `ba.make_core` solve of all trials;
    "loop": a Python loop over `ba.solve` (reuses the compiled solve of a single problem).
    Returns (states, info); info["fallback"]: trials the batched method left to the core."""
    import jax

    if method not in METHODS:
        raise ValueError(f"Monte Carlo method must be one of {', '.join(METHODS)}, got {method!r}.")
    t0 = time.perf_counter()
    info = {}
    if method == "batched" and len(problems) > 1:
        from ..ba.batched import solve_batch

        core = make_core(problems[0], names, loss=loss)
        vals, in_axes = batch_values(core, problems)
        out = solve_batch(core, vals, in_axes)
        states = final_state(out)
        states["intrinsics"] = states["intrinsics"][:, 0]
        info["fallback"] = int(out["num_fallback"])
    elif method == "vmap":
        core = make_core(problems[0], names, loss=loss)
        vals, in_axes = batch_values(core, problems)
        out = jax.block_until_ready(vmapped(core, in_axes)(vals))
        states = final_state(out)
        states["intrinsics"] = states["intrinsics"].reshape(len(problems), -1, states["intrinsics"].shape[-1])[:, 0]
        method = "vmap"
    else:  # "loop" (and "batched" with one trial: nothing to share)
        from ._solve import solve_problem

        outs = [solve_problem(p, names, loss=loss) for p in problems]
        states = {k: np.stack([getattr(o, k) for o in outs]) for k in ("intrinsics", "quat_wxyz", "translation", "points")}
        method = "loop"
    return states, {"method": method, "time_s": time.perf_counter() - t0, **info}


def run_trials(block, sc, intr0, prior, names, n_trials: int, *, triangulate=None,
               method: str = "batched") -> dict:
    """Per-trial metrics and their summary (mean, std, pooled RMS) plus the empirical scatter
    of check-point height errors (std over trials, RMS over check points)."""
    import jax
    import jax.numpy as jnp

    problems = trial_problems(block, sc, intr0, prior, n_trials)
    states, info = solve_trials(problems, names, method, sc.loss)
    tri = triangulate or checkpoint_triangulator(block)
    pix = np.stack([p.check_obs_pixels for p in problems])
    X = np.asarray(jax.vmap(tri)(jnp.asarray(states["intrinsics"]), jnp.asarray(states["quat_wxyz"]),
                                 jnp.asarray(states["translation"]), jnp.asarray(pix)))
    trials, errs = [], []
    for k in range(n_trials):
        met, err = evaluate(block, states["intrinsics"][k], X[k])
        trials.append(met)
        errs.append(err)
    errs = np.stack(errs)  # (n, n_chk, 3)
    summary = {}
    for key in _SUMMARY_KEYS:
        v = np.array([t[key] for t in trials])
        summary[key] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if n_trials > 1 else 0.0,
                        "pooled": float(np.sqrt(np.mean(v**2)))}
    summary["z_scatter_m"] = float(np.sqrt(np.mean(errs[..., 2].var(axis=0, ddof=1)))) if n_trials > 1 else None
    summary["xy_scatter_m"] = (float(np.sqrt(np.mean(errs[..., 0].var(0, ddof=1) + errs[..., 1].var(0, ddof=1))))
                               if n_trials > 1 else None)
    ie = {n: np.array([t["intrinsics_error"][n] for t in trials]) for n in trials[0]["intrinsics_error"]}
    summary["intrinsics_error_rms"] = {n: float(np.sqrt(np.mean(v**2))) for n, v in ie.items()}
    k1 = np.array([t["intrinsics_error"].get("k1", np.nan) for t in trials])
    dome = np.array([t["dome_amplitude_m"] for t in trials])
    summary["corr_k1_error_dome"] = (float(np.corrcoef(k1, dome)[0, 1])
                                     if n_trials > 2 and np.std(k1) > 0 and np.std(dome) > 0 else None)
    summary["trials"] = n_trials
    summary["method"] = info["method"]
    summary["solve_time_s"] = info["time_s"]
    if "fallback" in info:
        summary["fallback_trials"] = info["fallback"]
    return {"trials": trials, "summary": summary, "check_errors": errs}
