"""Many problems of one structure solved together on one shared linearisation (Monte Carlo).

The trials of a Monte Carlo share everything but their noise: the same observations of the
same points by the same images, the same control, minima a few posterior sigmas apart. A
vmapped Levenberg-Marquardt solves them as 32 independent solves in lock-step (each trial
builds and factors its own reduced camera system every step; on a CPU that costs more than a
loop). `solve_batch` shares that work instead:

1. one trial (the reference) is solved by the ordinary core (`Core`, LM to its tolerances);
2. every trial restarts from the reference's minimum (held parameters keep their own
   values) and the normal equations are linearised there once: the point blocks V^-1, the
   couplings W and the reduced camera system S, factored once (the plan's lineax solver);
3. each trial then iterates chord (simplified) Gauss-Newton steps
   d = -H_ref^-1 g(y), g = J(y)^T r(y) the trial's own exact gradient (one residual
   vector-Jacobian product), H_ref the shared Schur-factored Gauss-Newton matrix, accelerated
   by Anderson mixing of the last `anderson` steps (fewer steps, and much closer to the
   minimum at the stop, than plain chord steps). Trials run one after another
   (`lax.map`), each to its own convergence.

The iteration's fixed point is g(y) = 0: each trial's own stationary point, whatever the shared
matrix (it only sets the speed). Trial minima differ from the reference's by noise, so H_ref
is within O(noise) of each trial's own Gauss-Newton matrix; the error contracts by about that
factor per step and by the Gauss-Newton rate of the noisy residuals (4-9 steps to 1e-10 on the
benchmark block). A trial counts as converged when its step falls below `xtol` (max over
unknowns of |d| / (1 + |y|)). One that does not within `max_iterations` (a step `divergence`
times the smallest so far, no smaller step for STALL_ITERATIONS steps, a non-finite step, or
a singular shared matrix) is solved again by the ordinary core from its own start values, so
a failed shared solve never passes for a result (`out["shared"]` says which path each trial
took). Where trials differ too much for one matrix (a weakly controlled nadir block: focal
lengths 20 px apart under 3 m GNSS; robust losses with outliers at other places in every
trial), the iteration does not contract and those trials fall back: then the batch costs
about the loop's time plus ~12 wasted cheap steps a trial.

Assumed (checked): the free/fixed masks are the same in every trial (only values vary).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from . import _kernels as K
from .data import ProblemData, initial_unknowns, intr_cols_array, solution
from .lm import Termination, make_linear_solver
from .linear import ReducedCameraSystem
from .normal import cost_of, flat_camera_step, normal_blocks, residual_fn, split_step, to_flat
from .plan import Structure

__all__ = ["solve_batch", "take_trial", "gauss_newton_distance"]

_MASKS = ("pose_mask", "cov_pose_mask", "intr_mask", "point_mask")
STALL_ITERATIONS = 6  # no smaller step for this many iterations: not converging, hand over


def take_trial(data: ProblemData, in_axes: ProblemData, i: int) -> ProblemData:
    """Trial i of batched core inputs (leaves with in_axes 0 indexed, others shared)."""
    return jax.tree_util.tree_map(lambda a, ax: a if ax is None else a[i], data, in_axes,
                                  is_leaf=lambda x: x is None)


def _restart(st: Structure, data: ProblemData, ref: dict) -> ProblemData:
    """data with its start values moved to the reference solution `ref` where free (held
    poses, points and intrinsics keep their own values). Rotations move only where all three
    rotation degrees of freedom are free."""
    free_t = data.pose_mask[:, 3:] > 0
    free_r = jnp.all(data.pose_mask[:, :3] > 0, axis=1, keepdims=True)
    intr = data.intrinsics
    if st.k:
        cols = intr_cols_array(st.intr_cols)
        sub = jnp.where(data.intr_mask > 0, ref["intrinsics"][:, cols], intr[:, cols])
        intr = intr.at[:, cols].set(sub)
    return eqx.tree_at(
        lambda d: (d.intrinsics, d.quat_wxyz, d.translation, d.points), data,
        (intr, jnp.where(free_r, ref["quat_wxyz"], data.quat_wxyz),
         jnp.where(free_t, ref["translation"], data.translation),
         jnp.where(data.point_mask[:, None] > 0, ref["points"], data.points)))


def _shared_linearisation(st: Structure, options, data: ProblemData):
    """Gauss-Newton blocks at the start of `data` (rot = 0) and the lineax solver state of
    their reduced camera system (factored once)."""
    y0 = initial_unknowns(st, data)
    blocks = normal_blocks(st, y0, data, data.pose_mask)
    lam = jnp.zeros((), data.translation.dtype)
    Vinv = K.inv3(blocks.V)
    op = ReducedCameraSystem(blocks=blocks, Vinv=Vinv, lam=lam, data=data, st=st)
    solver = make_linear_solver(st, options)
    return blocks, Vinv, solver.init(op, {})


def _chord_solve(st: Structure, options, shared, data: ProblemData, *, xtol: float,
                 max_iterations: int, divergence: float, anderson: int = 0):
    """Chord Gauss-Newton (+ Anderson mixing of depth `anderson`, 0 = off) of one trial."""
    blocks, Vinv, lstate = shared
    solver = make_linear_solver(st, options)
    idx = data.index
    cmask, active = blocks.cmask, blocks.active

    def gradient(y):
        r, vjp = jax.vjp(lambda u: residual_fn(st, u, data), y)
        (g,) = vjp(r)
        return g, cost_of(r)

    def step(y):
        g, cost = gradient(y)
        gc = flat_camera_step(st, g) * cmask
        gp = jnp.where(active[:, None], g.pts, 0.0) if st.n_pt else g.pts
        q = jnp.einsum("pij,pj->pi", Vinv, gp)
        b = -(gc - to_flat(st, data, K.bmv(blocks.W, q[idx.obs_pt])))
        dc = solver.compute(lstate, b, {})[0] * cmask
        z = K.segsum(K.btv(blocks.W, K.ext(dc)[idx.obs_cols]), idx.obs_pt, st.n_pt)
        dp = -jnp.einsum("pij,pj->pi", Vinv, gp + z)
        dp = jnp.where(active[:, None], dp, 0.0)
        return split_step(st, dc, dp), cost, jnp.max(jnp.abs(jnp.concatenate([gc, gp.reshape(-1)])))

    def rel_norm(d, y):
        r = jax.tree_util.tree_map(lambda a, v: jnp.max(jnp.abs(a) / (1.0 + jnp.abs(v))), d, y)
        return jnp.max(jnp.stack(jax.tree_util.tree_leaves(r)))

    y0 = initial_unknowns(st, data)
    x0, unravel = ravel_pytree(y0)
    scale = 1.0 / (1.0 + jnp.abs(x0))  # the step norm's weights, fixed at the start
    big = jnp.asarray(jnp.inf, x0.dtype)
    m = max(int(anderson), 1)
    n_x = x0.shape[0]

    def cond(c):
        return (~c["done"]) & (c["it"] < max_iterations)

    def body(c):
        x, it = c["x"], c["it"]
        d, cost, gmax = step(unravel(x))
        f, _ = ravel_pytree(d)
        n = rel_norm(d, unravel(x))
        conv = jnp.isfinite(n) & (n <= xtol)
        # a step may exceed the previous one (the error contracts in H's norm, not in the
        # max-norm); only growth far past the smallest step so far counts as divergence
        improved = n < c["best"]
        best_it = jnp.where(improved, it, c["best_it"])
        diverged = (~jnp.isfinite(n) | (n > divergence * c["best"])
                    | (it - best_it >= STALL_ITERATIONS))
        if anderson:
            # Anderson acceleration (type II, depth m) of the fixed-point map x -> x + f(x):
            # the last m differences of x and f; gamma minimises |f - dF gamma| (weighted)
            slot = (it - 1) % m
            push = it > 0
            dX = jnp.where(push, c["dX"].at[slot].set(x - c["x_prev"]), c["dX"])
            dF = jnp.where(push, c["dF"].at[slot].set(f - c["f_prev"]), c["dF"])
            A = dF * scale
            G = A @ A.T
            reg = 1e-12 * jnp.trace(G) + jnp.finfo(x.dtype).tiny
            gamma = jnp.linalg.solve(G + reg * jnp.eye(m, dtype=x.dtype), A @ (f * scale))
            gamma = jnp.where(jnp.all(jnp.isfinite(gamma)), gamma, 0.0)
            x_new = x + f - gamma @ (dX + dF)
        else:
            dX, dF, x_new = c["dX"], c["dF"], x + f
        return dict(x=x_new, it=it + 1, done=conv | diverged, best=jnp.minimum(c["best"], n),
                    best_it=best_it,
                    conv=conv, x_prev=x, f_prev=f, dX=dX, dF=dF,
                    # converged: x plus its (negligible) plain step, not the extrapolated x_new
                    x_out=jnp.where(conv, x + f, x_new))

    zeros = jnp.zeros((m, n_x), x0.dtype)
    init = dict(x=x0, it=jnp.array(0), done=jnp.array(False), best=big, best_it=jnp.array(0),
                conv=jnp.array(False),
                x_prev=x0, f_prev=jnp.zeros_like(x0), dX=zeros, dF=zeros, x_out=x0)
    c = jax.lax.while_loop(cond, body, init)
    y, it, n, conv = unravel(c["x_out"]), c["it"], c["best"], c["conv"]
    _, cost, gmax = step(y)  # the final point's cost and gradient (and no further update)
    return y, dict(num_steps=it, converged=conv, smallest_step=n, final_cost=cost, gmax=gmax)


@functools.partial(jax.jit, static_argnums=(0, 1, 4, 5, 9))
def _batched(st, options, ref, data, in_axes, reference, xtol, max_iterations, divergence, anderson):
    in_axes = jax.tree_util.tree_unflatten(in_axes[0], in_axes[1])
    shared = _shared_linearisation(st, options, _restart(st, take_trial(data, in_axes, reference), ref))

    def one(d):
        d = _restart(st, d, ref)
        cost0 = cost_of(residual_fn(st, initial_unknowns(st, d), d))
        y, info = _chord_solve(st, options, shared, d, xtol=xtol, max_iterations=max_iterations,
                               divergence=divergence, anderson=anderson)
        out = solution(st, y, d)
        out.update(info, initial_cost=cost0)
        return out

    # trial after trial (lax.map), not vmapped: each stops at its own convergence, and the
    # gathers / scatter-adds of the gradient run faster unbatched on a CPU
    # (benchmarks/sim_montecarlo.py --no-vmap leaves the vmapped form out)
    leaves, treedef = jax.tree_util.tree_flatten(data)
    # the axes at data's leaves (a None field of data, e.g. no robust flags, is no leaf)
    axes = treedef.flatten_up_to(in_axes)
    varying = [a for a, ax in zip(leaves, axes) if ax is not None]

    def per_trial(vary):
        it = iter(vary)
        trial = [next(it) if ax is not None else a for a, ax in zip(leaves, axes)]
        return one(jax.tree_util.tree_unflatten(treedef, trial))

    return jax.lax.map(per_trial, varying)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _gn_distance(st, options, data, state):
    from .linear import schur_step

    d = _restart(st, data, state)
    y = initial_unknowns(st, d)
    blocks = normal_blocks(st, y, d, d.pose_mask)
    dc, dp = schur_step(st, blocks, d, 0.0, make_linear_solver(st, options))
    step = split_step(st, dc, dp)
    r = jax.tree_util.tree_map(lambda a, v: jnp.max(jnp.abs(a) / (1.0 + jnp.abs(v))), step, y)
    return jnp.max(jnp.stack(jax.tree_util.tree_leaves(r)))


def gauss_newton_distance(core, data: ProblemData, state: dict) -> float:
    """How far `state` (intrinsics, quat_wxyz, translation, points of one trial) is from that
    trial's minimum: the max over unknowns of |d| / (1 + |y|) of the full Gauss-Newton step
    from it on the trial's own (undamped) normal equations. An independent check of any
    solver's end point; near a minimum it estimates the remaining error to within the
    Gauss-Newton rate (a small fraction for small residuals)."""
    state = {k: jnp.asarray(state[k]) for k in ("intrinsics", "quat_wxyz", "translation", "points")}
    return float(_gn_distance(core.structure, core.options, data, state))


def solve_batch(core, data: ProblemData, in_axes: ProblemData, *, reference: int = 0,
                xtol: float = 1e-10, max_iterations: int = 20, divergence: float = 1e3,
                anderson: int = 4, fallback: bool = True) -> dict:
    """Solve every trial of `core.batch(problems)`'s (data, in_axes) on one shared
    linearisation (module docstring). Returns numpy arrays with a leading trial axis:
    intrinsics, quat_wxyz, translation, points, initial_cost, final_cost, num_steps,
    termination (a `Termination` code; XTOL when the shared iteration converged), successful,
    max_steps_reached, nonfinite (as `Core`'s), gmax (max |gradient| at the result),
    shared (True: solved on the shared linearisation; False: by the core, after the shared
    iteration did not converge; the reference trial counts as shared), plus
    reference_steps (the reference's LM steps) and num_fallback."""
    st = core.structure
    leaves_ax = jax.tree_util.tree_structure(data).flatten_up_to(in_axes)
    n = None
    for a, ax in zip(jax.tree_util.tree_leaves(data), leaves_ax):
        if ax is not None:
            n = a.shape[0]
            break
    if n is None:
        raise ValueError("solve_batch: no leaf of the data is batched (in_axes all None).")
    for name in _MASKS:
        if getattr(in_axes, name) is not None:
            raise ValueError(f"solve_batch: ProblemData.{name} differs between trials; the shared "
                             "linearisation needs one free/fixed pattern (solve such trials one "
                             "by one with the core).")
    ref_out = core(take_trial(data, in_axes, reference))
    ref_ok = bool(ref_out["successful"]) and not bool(ref_out["nonfinite"])
    flat_axes = jax.tree_util.tree_flatten(in_axes, is_leaf=lambda x: x is None)
    if not ref_ok:
        raise RuntimeError("solve_batch: the reference trial's solve did not converge "
                           f"({Termination(int(ref_out['termination'])).message}); solve the "
                           "trials one by one.")
    ref = {k: ref_out[k] for k in ("intrinsics", "quat_wxyz", "translation", "points")}
    dtype = np.asarray(data.translation).dtype
    out = _batched(st, core.options, ref, data, (flat_axes[1], tuple(flat_axes[0])), int(reference),
                   np.asarray(xtol, dtype), np.asarray(max_iterations, np.int32),
                   np.asarray(divergence, dtype), int(anderson))
    out = {k: np.array(v) for k, v in out.items()}
    conv = out.pop("converged").astype(bool)
    finite = np.isfinite(out["final_cost"]) & np.isfinite(out.pop("smallest_step"))
    out["shared"] = conv.copy()
    out["termination"] = np.where(conv, int(Termination.XTOL),
                                  np.where(finite, int(Termination.RUNNING),
                                           int(Termination.NONFINITE))).astype(np.int32)
    out["successful"] = conv.copy()
    out["max_steps_reached"] = ~conv & finite
    out["nonfinite"] = ~finite
    bad = np.flatnonzero(~conv)
    if fallback:
        for i in bad:
            o = core(take_trial(data, in_axes, int(i)))
            for k in ("intrinsics", "quat_wxyz", "translation", "points", "initial_cost",
                      "final_cost", "num_steps", "termination", "successful",
                      "max_steps_reached", "nonfinite"):
                out[k][i] = np.asarray(o[k])
            out["gmax"][i] = np.nan
    out["reference_steps"] = int(ref_out["num_steps"])
    out["num_fallback"] = int(bad.size) if fallback else 0
    return out
