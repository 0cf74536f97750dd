"""Figures of simulated blocks and dome experiments (matplotlib, Agg, PNG files).

Each function takes plain numbers (numpy / dicts from jaxcal.sim) and writes one PNG;
matplotlib is imported inside so `import jaxcal` stays fast.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_GROUP_COLOURS = {"nadir": "tab:blue", "oblique": "tab:red", "cross": "tab:green", "high": "tab:purple"}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    tmp.replace(path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def plot_flight_plans(blocks: dict, path) -> Path:
    """Flight plans side by side: footprints, camera stations by group, GCPs, check points.

    blocks: {title: SimBlock}.
    """
    plt = _plt()
    from matplotlib.patches import Polygon

    n = len(blocks)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.6), squeeze=False)
    for ax, (title, b) in zip(axes[0], blocks.items()):
        d = b.design
        for fp, g in zip(b.footprints, b.image_group):
            ax.add_patch(Polygon(fp, closed=True, fill=False, lw=0.4, alpha=0.35,
                                 ec=_GROUP_COLOURS.get(g, "grey")))
        for g in dict.fromkeys(b.image_group):
            sel = np.array([x == g for x in b.image_group])
            ax.plot(b.centers[sel, 0], b.centers[sel, 1], "o", ms=3, color=_GROUP_COLOURS.get(g, "grey"),
                    label=f"{g} ({sel.sum()})")
        ax.plot(b.points[:, 0], b.points[:, 1], ".", ms=0.8, color="0.6", zorder=0)
        ax.plot(b.check_xyz[:, 0], b.check_xyz[:, 1], "x", color="k", ms=4, label="check points")
        if len(b.gcp_point):
            g = b.gcp_xyz
            ax.plot(g[:, 0], g[:, 1], "^", color="orange", mec="k", ms=8, label="GCPs")
        hx, hy = d.width_m / 2, d.length_m / 2
        ax.plot([-hx, hx, hx, -hx, -hx], [-hy, -hy, hy, hy, -hy], "k--", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(f"{title}\n{b.num_images} images, H = {d.height_m:g} m", fontsize=9)
        ax.set_xlabel("X east (m)")
        ax.set_ylabel("Y north (m)")
        ax.legend(fontsize=6, loc="upper right")
    fig.suptitle("Flight plans: image footprints, stations, GCPs and check points", fontsize=10)
    return _save(fig, path)


def plot_dome_heatmaps(results: list[dict], path) -> Path:
    """Check-point height error maps, one panel per scenario.

    results: [{"name", "check_xyz" (n, 3), "dz" (n,), "dome_amplitude_m"}]; check points on a
    square grid are drawn as an image, others as a scatter. Colour scale symmetric per panel.
    """
    plt = _plt()
    n = len(results)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, r in zip(axes.ravel(), results):
        xyz, dz = np.asarray(r["check_xyz"]), 1000 * np.asarray(r["dz"])
        lim = max(np.max(np.abs(dz)), 1e-3)
        k = int(round(np.sqrt(len(dz))))
        if k * k == len(dz):
            order = np.lexsort((xyz[:, 0], xyz[:, 1]))
            img = dz[order].reshape(k, k)
            ext = [xyz[:, 0].min(), xyz[:, 0].max(), xyz[:, 1].min(), xyz[:, 1].max()]
            im = ax.imshow(img, origin="lower", extent=ext, cmap="RdBu_r", vmin=-lim, vmax=lim,
                           interpolation="bicubic")
        else:
            im = ax.scatter(xyz[:, 0], xyz[:, 1], c=dz, cmap="RdBu_r", vmin=-lim, vmax=lim, s=30)
        fig.colorbar(im, ax=ax, shrink=0.8, label="Z error (mm)")
        amp = 1000 * r["dome_amplitude_m"]
        ax.set_title(f"{r['name']}\ndome {amp:+.1f} mm ({'dome' if amp > 0 else 'bowl'})", fontsize=8)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
    fig.suptitle("Check-point height error (estimated - true); red = too high", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_rmse_bars(names, z_rmse_m, xy_rmse_m, path, z_sigma_m=None) -> Path:
    """Grouped bars of check-point RMSE (Z and horizontal) per scenario, in mm, log scale."""
    plt = _plt()
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6, 1.0 * len(names) + 2), 4))
    ax.bar(x - 0.2, 1000 * np.asarray(z_rmse_m), 0.4, label="Z RMSE", color="tab:red")
    ax.bar(x + 0.2, 1000 * np.asarray(xy_rmse_m), 0.4, label="XY RMSE", color="tab:blue")
    if z_sigma_m is not None:
        zs = np.array([np.nan if v is None else 1000 * v for v in z_sigma_m], float)
        ax.plot(x - 0.2, zs, "k_", ms=14, mew=2, label="Z posterior sigma")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=30, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("check-point error (mm)")
    ax.set_title("Check-point RMSE per scenario", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", which="both", alpha=0.3)
    return _save(fig, path)


def plot_intrinsics_table(names, errors: list[dict], path, params=None) -> Path:
    """A table image of recovered-minus-true intrinsics per scenario."""
    plt = _plt()
    params = params or [p for p in errors[0] if any(abs(e.get(p, 0.0)) > 0 for e in errors)] or list(errors[0])
    cells = [[_fmt(e.get(p)) for p in params] for e in errors]
    fig, ax = plt.subplots(figsize=(1.1 * len(params) + 2.5, 0.35 * len(names) + 1.0))
    ax.axis("off")
    t = ax.table(cellText=cells, rowLabels=list(names), colLabels=list(params), loc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(7)
    t.scale(1, 1.3)
    ax.set_title("Intrinsics error (estimated - true; f, c in px)", fontsize=9)
    return _save(fig, path)


def plot_dome_law(entries: list[dict], path) -> Path:
    """Measured paraboloid amplitude against the dome law dk1 D^2 / (4 H)."""
    plt = _plt()
    pred = np.array([e["predicted_m"] for e in entries])
    meas = np.array([e["measured_m"] for e in entries])
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    lim = 1.15 * max(np.max(np.abs(pred)), np.max(np.abs(meas)), 1e-3)
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="dome law")
    ax.fill_between([-lim, lim], [-1.15 * lim, 1.15 * lim], [-0.85 * lim, 0.85 * lim], color="0.9",
                    label="+-15 %")
    for e in entries:
        ax.plot(e["predicted_m"], e["measured_m"], "o", label=f"dk1={e['dk1']:+g}, D={e['width_m']:g}, H={e['height_m']:g}")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("predicted dk1 D^2 / (4 H) (m)")
    ax.set_ylabel("measured centre-to-edge amplitude (m)")
    ax.set_title("Dome law (k1 held fixed and wrong)", fontsize=10)
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _fmt(v) -> str:
    if v is None:
        return "-"
    v = float(v)
    if v == 0:
        return "0"
    return f"{v:.2e}" if abs(v) < 1e-2 else f"{v:.3f}"
