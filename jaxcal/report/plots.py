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


def _plan_limits(blocks) -> tuple[float, float, float, float]:
    """One extent for every flight-plan panel: the area, the stations and the footprints of
    the vertical images (oblique footprints reach far out and are clipped, so obliques do not
    change a panel's scale)."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for b in blocks.values():
        d = b.design
        pts = [np.array([[-d.width_m / 2, -d.length_m / 2], [d.width_m / 2, d.length_m / 2]]), b.centers[:, :2]]
        pts += [np.asarray(fp) for fp, g in zip(b.footprints, b.image_group) if g != "oblique"]
        p = np.concatenate(pts)
        lo, hi = np.minimum(lo, p.min(0)), np.maximum(hi, p.max(0))
    pad = 0.04 * (hi - lo).max()
    return lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad


def plot_flight_plans(blocks: dict, path) -> Path:
    """Flight plans side by side on one scale: footprints, camera stations by group, GCPs,
    check points. blocks: {title: SimBlock}."""
    plt = _plt()
    from matplotlib.patches import Polygon

    n = len(blocks)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 5.0), squeeze=False, sharex=True, sharey=True,
                             layout="constrained")
    x0, x1, y0, y1 = _plan_limits(blocks)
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
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        obl = " (oblique footprints clipped)" if "oblique" in b.image_group else ""
        ax.set_title(f"{title}\n{b.num_images} images, H = {d.height_m:g} m{obl}", fontsize=9)
        ax.set_xlabel("X east (m)")
        ax.set_ylabel("Y north (m)")
        ax.legend(fontsize=6, loc="upper right")
    fig.suptitle("Flight plans: image footprints, stations, GCPs and check points", fontsize=10)
    return _save(fig, path)


def plot_dome_heatmaps(results: list[dict], path, shared_scale: bool = True) -> Path:
    """Check-point height error maps, one panel per scenario, check points marked.

    results: [{"name", "check_xyz" (n, 3), "dz" (n,), "dome_amplitude_m", optional
    "dome_amplitude_se_m", "dome_shape", "draws" (trials the dz are a mean of), "group"}];
    check points on a square grid are drawn as an image, others as a scatter. shared_scale
    (default): one symmetric colour scale for all panels of a group (the scenarios are
    compared, so +-30 mm must look paler than +-800 mm); each group starts a new row with one
    colour bar; a panel whose errors exceed twice every other panel's saturates (its title
    says so) rather than washing out the rest. False: one scale per panel.
    """
    plt = _plt()
    groups: dict = {}
    for r in results:
        groups.setdefault(r.get("group", ""), []).append(r)
    cols = min(4, max(len(g) for g in groups.values()))
    rows_of = {k: int(np.ceil(len(g) / cols)) for k, g in groups.items()}
    nrows = sum(rows_of.values())
    fig, axes = plt.subplots(nrows, cols, figsize=(3.9 * cols + 0.8, 3.7 * nrows), squeeze=False,
                             layout="constrained")
    row = 0
    for key, rs in groups.items():
        ax_g = axes[row:row + rows_of[key]].ravel()
        row += rows_of[key]
        for ax in ax_g[len(rs):]:
            ax.axis("off")
        peaks = [max(np.max(np.abs(1000 * np.asarray(r["dz"]))), 1e-3) for r in rs]
        # one panel far beyond the rest (a constant offset) saturates instead of blanking them
        glim = _clip_limit(peaks) or max(peaks)
        for ax, r in zip(ax_g, rs):
            xyz, dz = np.asarray(r["check_xyz"]), 1000 * np.asarray(r["dz"])
            lim = glim if shared_scale else max(np.max(np.abs(dz)), 1e-3)
            k = int(round(np.sqrt(len(dz))))
            if k * k == len(dz):
                order = np.lexsort((xyz[:, 0], xyz[:, 1]))
                img = dz[order].reshape(k, k)
                ext = [xyz[:, 0].min(), xyz[:, 0].max(), xyz[:, 1].min(), xyz[:, 1].max()]
                im = ax.imshow(img, origin="lower", extent=ext, cmap="RdBu_r", vmin=-lim, vmax=lim,
                               interpolation="bicubic")
            else:
                im = ax.scatter(xyz[:, 0], xyz[:, 1], c=dz, cmap="RdBu_r", vmin=-lim, vmax=lim, s=30)
            ax.plot(xyz[:, 0], xyz[:, 1], "o", ms=3, mfc="none", mec="k", mew=0.6)
            if not shared_scale:
                fig.colorbar(im, ax=ax, shrink=0.85, label="Z error (mm)")
            amp = 1000 * r["dome_amplitude_m"]
            se = r.get("dome_amplitude_se_m")
            shape = r.get("dome_shape", "dome" if amp > 0 else "bowl")
            draws = r.get("draws", 1)
            dome = (f"dome {amp:+.1f} +- {1000 * se:.1f} mm ({shape})" if se is not None
                    else f"dome {amp:+.1f} mm ({shape})")
            what = f"mean of {draws} draws" if draws > 1 else "one draw"
            if np.max(np.abs(dz)) > lim:
                what += f"; beyond the scale (mean {np.mean(dz):+.0f} mm)"
            ax.set_title(f"{r['name']}\n{dome}; {what}", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlabel("X east (m)", fontsize=8)
            ax.set_ylabel("Y north (m)", fontsize=8)
            ax.tick_params(labelsize=7)
        if shared_scale:
            cb = fig.colorbar(im, ax=list(ax_g), shrink=0.9, aspect=30)
            cb.set_label(f"Z error (mm){', ' + key if key else ''}; scale shared", fontsize=8)
    fig.suptitle("Check-point height error (estimated - true; red = too high; o = check point)", fontsize=10)
    return _save(fig, path)


def _clip_limit(values, factor: float = 2.0) -> float | None:
    """A limit that keeps one outlier from flattening the others: 1.3 x the second largest
    value when the largest is over `factor` times it (None: no clip)."""
    v = np.sort(np.asarray([x for x in values if np.isfinite(x)]))
    if len(v) < 3 or v[-1] <= factor * v[-2]:
        return None
    return 1.3 * v[-2]


def plot_rmse_bars(names, z_rmse_m, xy_rmse_m, path, z_sigma_m=None, z_std_m=None, xy_std_m=None) -> Path:
    """Grouped bars of check-point RMSE (Z and horizontal) per scenario, in mm, linear axis.
    A bar more than twice the next is cut at the axis top and its value written on it.
    z_std_m/xy_std_m: std of the RMSE over Monte Carlo trials (error bars)."""
    plt = _plt()
    x = np.arange(len(names))
    z, xy = 1000 * np.asarray(z_rmse_m, float), 1000 * np.asarray(xy_rmse_m, float)
    zs = (np.array([np.nan if v is None else 1000 * v for v in z_sigma_m], float)
          if z_sigma_m is not None else np.full(len(names), np.nan))
    fig, ax = plt.subplots(figsize=(max(6, 1.0 * len(names) + 2), 4.2))
    def err(s):
        if s is None or all(v is None for v in s):
            return None
        return 1000 * np.array([0 if v is None else v for v in s], float)

    ax.bar(x - 0.2, z, 0.4, yerr=err(z_std_m), capsize=2, label="Z RMSE", color="tab:red")
    ax.bar(x + 0.2, xy, 0.4, yerr=err(xy_std_m), capsize=2, label="XY RMSE", color="tab:blue")
    if np.isfinite(zs).any():
        ax.plot(x - 0.2, zs, "k_", ms=14, mew=2, label="Z posterior sigma")
    top = _clip_limit(np.concatenate([z, xy, zs]))
    if top is not None:
        ax.set_ylim(0, top)
        cut = ([(xi - 0.2, v) for xi, v in zip(x, z)] + [(xi + 0.2, v) for xi, v in zip(x, xy)]
               + [(xi - 0.2, v) for xi, v in zip(x, zs)])
        for xi, v in cut:
            if np.isfinite(v) and v > top:
                ax.annotate(f"{v:.0f} mm (cut)", (xi, top), xytext=(0, 2), textcoords="offset points",
                            ha="center", va="bottom", fontsize=7, color="k", annotation_clip=False)
    else:
        ax.set_ylim(0, None)
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("check-point error (mm)")
    ax.set_title("Check-point RMSE per scenario", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


_PARAM_UNITS = {"f": "px", "fx": "px", "fy": "px", "cx": "px", "cy": "px"}


def plot_intrinsics_errors(names, errors: list[dict], path, sigmas: list[dict] | None = None,
                           params=None) -> Path:
    """Estimated - true intrinsics per scenario, one panel per parameter, with posterior
    1-sigma bars where the scenario estimated the parameter (held ones have none). A zero
    line marks the truth; focal length and principal point in px, distortion unitless."""
    plt = _plt()
    params = params or [p for p in errors[0] if any(abs(e.get(p, 0.0)) > 0 for e in errors)] or list(errors[0])
    sigmas = sigmas or [{} for _ in errors]
    ncol = min(len(params), 5)
    nrow = int(np.ceil(len(params) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(2.6 * ncol + 1.6, 0.28 * len(names) * nrow + 1.2 * nrow),
                             squeeze=False, sharey=True, layout="constrained")
    y = np.arange(len(names))[::-1]
    for ax in axes.ravel()[len(params):]:
        ax.axis("off")
    for ax, p in zip(axes.ravel(), params):
        v = np.array([np.nan if e.get(p) is None else e[p] for e in errors], float)
        s = np.array([sg.get(p, np.nan) if sg else np.nan for sg in sigmas], float)
        has = np.isfinite(s)
        ax.axvline(0, color="k", lw=0.8)
        ax.errorbar(v[has], y[has], xerr=s[has], fmt="o", ms=4, color="tab:blue", capsize=2,
                    label="estimated +- 1 sigma")
        ax.plot(v[~has], y[~has], "s", ms=4, color="tab:orange", label="held (no sigma)")
        ax.set_title(f"{p} ({_PARAM_UNITS.get(p, 'unitless')})", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.xaxis.get_offset_text().set_fontsize(7)
        ax.grid(axis="x", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_yticks(y)
        ax.set_yticklabels(list(names), fontsize=7)
    axes.ravel()[0].legend(fontsize=6, loc="best")
    fig.suptitle("Intrinsics error (estimated - true) with posterior 1-sigma bars", fontsize=10)
    return _save(fig, path)


def plot_intrinsics_table(names, errors: list[dict], path, params=None, sigmas=None) -> Path:
    """Former table image; now the error plot of `plot_intrinsics_errors`."""
    return plot_intrinsics_errors(names, errors, path, sigmas=sigmas, params=params)


def plot_dome_law(entries: list[dict], path) -> Path:
    """Measured paraboloid amplitude against the dome law dk1 D^2 / (4 H) for every (dk1,
    geometry) entry (markers by geometry), and measured / predicted against dk1.

    entries: [{"dk1", "width_m", "height_m", "predicted_m", "measured_m", optional "geometry"}].
    """
    plt = _plt()
    pred = np.array([e["predicted_m"] for e in entries])
    meas = np.array([e["measured_m"] for e in entries])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4.6), layout="constrained")
    lim = 1.15 * max(np.max(np.abs(pred)), np.max(np.abs(meas)), 1e-3)
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="dome law (measured = predicted)")
    ax.fill_between([-lim, lim], [-1.15 * lim, 1.15 * lim], [-0.85 * lim, 0.85 * lim], color="0.9",
                    label="+-15 %")
    geo = {}
    for e in entries:
        g = e.get("geometry") or f"D={e['width_m']:g} m, H={e['height_m']:g} m"
        geo.setdefault(f"{g}", []).append(e)
    markers = "osD^v<>p"
    for (g, es), mk in zip(geo.items(), markers * 4):
        p = np.array([e["predicted_m"] for e in es])
        m = np.array([e["measured_m"] for e in es])
        d = np.array([e["dk1"] for e in es])
        line, = ax.plot(p, m, mk, ms=6, mfc="none", mew=1.5, label=g)
        with np.errstate(divide="ignore", invalid="ignore"):
            ax2.plot(d, m / p, mk, ms=6, mfc="none", mew=1.5, color=line.get_color(), label=g)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("predicted dk1 D^2 / (4 H) (m)")
    ax.set_ylabel("measured centre-to-edge amplitude (m)")
    ax.set_title("Dome law (k1 held fixed and wrong)", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    ax2.axhline(1.0, color="k", lw=0.8)
    ax2.axhspan(0.85, 1.15, color="0.9")
    ax2.axvline(0.0, color="0.5", lw=0.5)
    ax2.set_xlabel("dk1 (normalised image coordinates)")
    ax2.set_ylabel("measured / predicted")
    ax2.set_title("Ratio to the prediction (grey: +-15 %)", fontsize=10)
    ax2.grid(alpha=0.3)
    return _save(fig, path)


def _fmt(v) -> str:
    if v is None:
        return "-"
    v = float(v)
    if v == 0:
        return "0"
    return f"{v:.2e}" if abs(v) < 1e-2 else f"{v:.3f}"
