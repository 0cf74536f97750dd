"""Plots of `jaxcal design`: the plan before and after (stations, footprints, GCPs, check
points), the objective per evaluation with the grid baseline, and the predicted check-point Z
sigma maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import network as N

_COLORS = {0: "tab:blue", 1: "tab:red", 2: "tab:green", 3: "tab:purple"}
_LABELS = {0: "nadir", 1: "oblique", 2: "cross strip", 3: "second height"}


def footprints(net: N.Network, x) -> np.ndarray:
    """Ground corners (n, 4, 2) of each image (pinhole rays onto the terrain base; a plotting
    aid, distortion ignored)."""
    R, C, _ = (np.asarray(a) for a in N.geometry(net, x))
    cam = net.design.camera
    f = cam.focal_px
    cx, cy = cam.width_px / 2 + cam.cx_offset_px, cam.height_px / 2 + cam.cy_offset_px
    W, H = cam.width_px, cam.height_px
    corners = np.array([[0, 0], [W, 0], [W, H], [0, H]], float)
    rays = np.column_stack([(corners[:, 0] - cx) / f, (corners[:, 1] - cy) / f, np.ones(4)])
    out = np.zeros((len(C), 4, 2))
    z0 = net.design.terrain.base_m
    for i in range(len(C)):
        r = rays @ R[i].T
        s = (z0 - C[i, 2]) / np.minimum(r[:, 2], -1e-3)
        out[i] = C[i, :2] + s[:, None] * r[:, :2]
    return out


def _plan_axes(ax, net, x, title):
    R, C, P = (np.asarray(a) for a in N.geometry(net, x))
    fp = footprints(net, x)
    for i in range(len(C)):
        g = int(net.group[i])
        poly = np.vstack([fp[i], fp[i][:1]])
        ax.plot(poly[:, 0], poly[:, 1], color=_COLORS[g], lw=0.4, alpha=0.35)
    for g in np.unique(net.group):
        m = net.group == g
        ax.scatter(C[m, 0], C[m, 1], s=12, color=_COLORS[int(g)], label=f"{_LABELS[int(g)]} ({m.sum()})")
    ng, nc = len(net.gcp_xy), len(net.check_xy)
    if ng and net.scenario.use_gcp:
        ax.scatter(P[:ng, 0], P[:ng, 1], marker="^", s=60, color="k", label="GCP")
    ax.scatter(P[ng:ng + nc, 0], P[ng:ng + nc, 1], marker="x", s=25, color="tab:orange", label="check point")
    d = net.design
    ax.add_patch(__import__("matplotlib.patches", fromlist=["Rectangle"]).Rectangle(
        (-d.width_m / 2, -d.length_m / 2), d.width_m, d.length_m, fill=False, ls="--", color="0.4"))
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("X east (m)")
    ax.set_ylabel("Y north (m)")
    r = 0.9 * max(d.width_m, d.length_m)  # the same window for both plans (oblique footprints reach far)
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper right")


def write_plots(folder: Path, result: dict, initial_net: N.Network, best) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    mm = 1000.0 if result["objective_unit"] == "m" else 1.0
    unit = "mm" if mm == 1000.0 else ""
    obj = result["objective"]

    def describe(net, params, value):
        p = ", ".join(f"{k} {v:.1f}" for k, v in params.items())
        return f"{p}\n{net.num_images} images, {obj} {mm * value:.2f} {unit}"

    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    _plan_axes(axes[0], initial_net, initial_net.x0,
               "initial plan: " + describe(initial_net, result["initial"]["params"], result["initial"]["value"]))
    _plan_axes(axes[1], best.net, best.x_opt,
               f"designed plan ({best.label}): " + describe(best.net, result["optimised"]["params"],
                                                            result["optimised"]["value"]))
    fig.tight_layout()
    fig.savefig(folder / "plan.png", dpi=110)
    plt.close(fig)

    d = len(best.net.names)
    fig, axes = plt.subplots(1, 2 if d == 2 else 1, figsize=(12 if d == 2 else 6.5, 4.8))
    ax0 = axes[0] if d == 2 else axes
    for c in result["choices"]:
        v = [mm * h["value"] for h in c["history"]]
        ax0.plot(np.arange(1, len(v) + 1), v, "o-", ms=3, label=f"gradient search: {c['label']}")
    gb = result["grid_baseline"]
    if gb["evaluations"]:
        ax0.axhline(mm * gb["best_value"], color="k", ls="--",
                    label=f"grid best ({gb['evaluations']} evaluations)")
    ax0.set_xlabel("evaluation (value + gradient; the first ones: start points)")
    ax0.set_ylabel(f"{obj} ({unit})" if unit else obj)
    ax0.set_title("objective per evaluation")
    ax0.legend(fontsize=8)
    if d == 2:
        ch = next(c for c in result["choices"] if c["label"] == best.label)
        g = ch["grid"]
        a0, a1 = (np.asarray(a) for a in g["axes"])
        vals = mm * np.asarray(g["values"]).reshape(len(a0), len(a1))
        lo = float(np.nanmin(vals))
        # the valley, not the far corners: colours from the best value to 2x it
        cs = axes[1].contourf(a0, a1, vals.T, levels=np.linspace(lo, 2 * lo, 21), cmap="viridis",
                              extend="max")
        fig.colorbar(cs, ax=axes[1], label=f"{obj} ({unit})" if unit else obj)
        path = np.array([[h["params"][n] for n in best.net.names] for h in ch["history"]])
        k = int(ch.get("num_starts", 1))
        axes[1].plot(path[:k, 0], path[:k, 1], "wo", ms=4, mfc="none", label="start points")
        b = int(np.argmin([h["value"] for h in ch["history"][:k]]))
        run = np.vstack([path[b:b + 1], path[k:]])
        axes[1].plot(run[:, 0], run[:, 1], "w.-", lw=1, label="L-BFGS-B from the best start")
        axes[1].plot(*best.x_opt, "r*", ms=14, label="optimum")
        gbp = g["best_params"]
        axes[1].plot(gbp[best.net.names[0]], gbp[best.net.names[1]], "ks", mfc="none", ms=10, label="grid best")
        axes[1].set_xlabel(best.net.names[0])
        axes[1].set_ylabel(best.net.names[1])
        axes[1].set_title(f"grid baseline ({best.label})")
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "history.png", dpi=110)
    plt.close(fig)

    sig = result["check_sigma_z_m"]
    vmax = 1000 * max(max(sig["initial"]), max(sig["optimised"]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, net, x, key, title in ((axes[0], initial_net, initial_net.x0, "initial", "initial plan"),
                                   (axes[1], best.net, best.x_opt, "optimised", "designed plan")):
        _, _, P = (np.asarray(a) for a in N.geometry(net, x))
        ng, nc = len(net.gcp_xy), len(net.check_xy)
        s = 1000 * np.asarray(sig[key])
        sc = ax.scatter(P[ng:ng + nc, 0], P[ng:ng + nc, 1], c=s, s=120, cmap="magma_r", vmin=0, vmax=vmax)
        ax.set_title(f"{title}: predicted Z sigma, RMS {np.sqrt(np.mean(s**2)):.1f} mm", fontsize=9)
        ax.set_xlabel("X east (m)")
        ax.set_ylabel("Y north (m)")
        ax.set_aspect("equal")
        fig.colorbar(sc, ax=ax, label="Z sigma (mm)")
    fig.tight_layout()
    fig.savefig(folder / "sigma_map.png", dpi=110)
    plt.close(fig)
