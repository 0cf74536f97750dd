"""Monte Carlo over measurement/control noise: N trials of one scenario in one compiled solve.

The block structure (observations, GCPs, priors) is fixed, only the noise changes, so every
trial has the same shapes and `jax.vmap(ba.make_core(...))` runs them together.
"""

from __future__ import annotations

import time

import numpy as np

from .block import draw_noise, make_problem

_SUMMARY_KEYS = ("z_rmse_m", "xy_rmse_m", "x_rmse_m", "y_rmse_m", "z_mean_m", "dome_amplitude_m",
                 "dome_percent_of_height")


def _get(out, *names):
    """First present field of a core output (dict, namedtuple or module)."""
    for n in names:
        if isinstance(out, dict) and n in out:
            return out[n]
        if hasattr(out, n):
            return getattr(out, n)
    raise KeyError(f"core output has none of {names}: {type(out).__name__}")


def final_state(out) -> dict:
    """intrinsics, quat_wxyz, translation, points of a core output (batched or not)."""
    return {k: np.asarray(_get(out, k)) for k in ("intrinsics", "quat_wxyz", "translation", "points")}


def trial_problems(block, sc, intr0, prior, n_trials: int):
    """The noisy problems of trials 0..n-1 (trial k uses noise seed [sc.seed, k])."""
    return [make_problem(block, sc.noise, draws=draw_noise(block, sc.noise, [sc.seed, k]),
                         intrinsics=intr0, intrinsic_prior=prior, gcp=sc.use_gcp)
            for k in range(n_trials)]


def make_batched_core(problem, names, covariance: bool = False):
    """(core, jit(vmap(core))) for problems shaped like `problem`."""
    import jax

    from .. import ba
    from ._solve import default_options, make_refine

    core = ba.make_core(problem, make_refine(names), ba.Gauge.controlled(),
                        default_options(covariance=covariance))
    return core, jax.jit(jax.vmap(core))


def stack_values(core, problems):
    import jax
    import jax.numpy as jnp

    vals = [core.values(p) for p in problems]
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *vals)


def solve_trials(problems, names):
    """Final states (dict of (n, ...) arrays) of all problems: vmapped core when available,
    else a Python loop over ba.solve. Returns (states, info)."""
    import jax

    from .. import ba

    t0 = time.perf_counter()
    if hasattr(ba, "make_core"):
        core, batched = make_batched_core(problems[0], names)
        vals = stack_values(core, problems)
        out = jax.block_until_ready(batched(vals))
        states = final_state(out)
        states["intrinsics"] = states["intrinsics"].reshape(len(problems), -1, states["intrinsics"].shape[-1])[:, 0]
        method = "vmap"
    else:  # pragma: no cover - solver without make_core
        from ._solve import solve_problem

        outs = [solve_problem(p, names, covariance=False) for p in problems]
        states = {k: np.stack([getattr(o, k) for o in outs]) for k in ("intrinsics", "quat_wxyz", "translation", "points")}
        method = "loop"
    return states, {"method": method, "time_s": time.perf_counter() - t0}


def run_trials(block, sc, intr0, prior, names, n_trials: int, *, triangulate=None) -> dict:
    """Per-trial metrics and their summary (mean, std, pooled RMS) plus the empirical scatter
    of check-point height errors (std over trials, RMS over check points)."""
    import jax
    import jax.numpy as jnp

    from .dome import checkpoint_triangulator, evaluate

    problems = trial_problems(block, sc, intr0, prior, n_trials)
    states, info = solve_trials(problems, names)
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
    summary["trials"] = n_trials
    summary["method"] = info["method"]
    summary["solve_time_s"] = info["time_s"]
    return {"trials": trials, "summary": summary, "check_errors": errs}
