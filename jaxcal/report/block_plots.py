"""Figures of the quality report of a real block (matplotlib, Agg, PNG files).

The items a Pix4D, Metashape or ODM user looks for: the residual field over the sensor, RMS
per image, the correlation of the intrinsics, the overlap map, control-point and
camera-position residuals, height differences between strategies, intrinsics and check-point
errors compared across strategies. Each function takes numpy arrays and writes one PNG; the
binned statistics behind the maps are the pure functions `bin_residuals` and `grid_median`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import _plt, _save

_MIN_BIN_OBS = 5  # residual-field bins with fewer observations are left blank
_MAX_BARS = 100  # per-image RMS: beyond this many images only the worst _MAX_BARS are drawn


def bin_residuals(pixels, residuals, width, height, bins=(8, 6)):
    """Per-bin statistics of image residuals over the sensor.

    pixels (n, 2) observation positions in px, residuals (n, 2) px, bins = (nx, ny) bins
    across the width and the height. Returns (mean_vec (ny, nx, 2) px, rms (ny, nx) px,
    count (ny, nx)); row j covers y in [j, j+1) * height / ny (image rows, y down), and rms is
    sqrt(mean(dx^2 + dy^2)). Empty bins are NaN; observations outside 0..width x 0..height or
    with non-finite values are ignored, and x == width / y == height fall in the last bin.
    """
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    res = np.asarray(residuals, np.float64).reshape(-1, 2)
    if px.shape != res.shape:
        raise ValueError(f"bin_residuals(pixels, residuals) need equal shapes (n, 2), got "
                         f"{px.shape} and {res.shape}.")
    nx, ny = (int(b) for b in bins)
    if nx < 1 or ny < 1 or width <= 0 or height <= 0:
        raise ValueError(f"bin_residuals(width, height, bins) must be positive, got "
                         f"width={width}, height={height}, bins={bins}.")
    ok = (np.all(np.isfinite(px), 1) & np.all(np.isfinite(res), 1)
          & (px[:, 0] >= 0) & (px[:, 0] <= width) & (px[:, 1] >= 0) & (px[:, 1] <= height))
    px, res = px[ok], res[ok]
    ix = np.minimum((px[:, 0] * (nx / width)).astype(np.int64), nx - 1)
    iy = np.minimum((px[:, 1] * (ny / height)).astype(np.int64), ny - 1)
    flat = iy * nx + ix
    count = np.bincount(flat, minlength=nx * ny).astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.stack([np.bincount(flat, res[:, k], nx * ny) / count for k in (0, 1)], -1)
        rms = np.sqrt(np.bincount(flat, (res**2).sum(1), nx * ny) / count)
    return mean.reshape(ny, nx, 2), rms.reshape(ny, nx), count.reshape(ny, nx)


def default_cell_m(xy) -> float:
    """About 1/40 of the larger side of the bounding box of `xy` (n, 2), in m (1 m if flat)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    xy = xy[np.all(np.isfinite(xy), 1)]
    if len(xy) == 0:
        return 1.0
    extent = float(np.max(xy.max(0) - xy.min(0)))
    return extent / 40.0 if extent > 0 else 1.0


def grid_median(xy, values, cell_m):
    """Median of `values` per square ground cell of side `cell_m`.

    xy (n, 2), values (n,). Edges start at the minimum x / y and step by cell_m until they
    cover the maximum (which falls in the last cell). Returns (grid (ny, nx), x_edges (nx+1,),
    y_edges (ny+1,)); grid[j, i] covers y_edges[j]..y_edges[j+1], x_edges[i]..x_edges[i+1],
    NaN where no point falls. Points with non-finite xy or value are ignored.
    """
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    v = np.asarray(values, np.float64).reshape(-1)
    if len(v) != len(xy):
        raise ValueError(f"grid_median(xy, values) need one value per point, got {len(xy)} "
                         f"points and {len(v)} values.")
    cell_m = float(cell_m)
    if not cell_m > 0:
        raise ValueError(f"grid_median(cell_m=...) must be positive, got {cell_m}.")
    ok = np.all(np.isfinite(xy), 1) & np.isfinite(v)
    xy, v = xy[ok], v[ok]
    if len(v) == 0:
        return np.full((1, 1), np.nan), np.array([0.0, cell_m]), np.array([0.0, cell_m])
    lo = xy.min(0)
    n = np.maximum(np.ceil((xy.max(0) - lo) / cell_m).astype(np.int64), 1)
    nx, ny = int(n[0]), int(n[1])
    x_edges = lo[0] + cell_m * np.arange(nx + 1)
    y_edges = lo[1] + cell_m * np.arange(ny + 1)
    ix = np.minimum(((xy[:, 0] - lo[0]) / cell_m).astype(np.int64), nx - 1)
    iy = np.minimum(((xy[:, 1] - lo[1]) / cell_m).astype(np.int64), ny - 1)
    flat = iy * nx + ix
    order = np.lexsort((v, flat))  # by cell, then by value
    vs = v[order]
    count = np.bincount(flat, minlength=nx * ny)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    grid = np.full(nx * ny, np.nan)
    has = count > 0
    c, s = count[has], start[has]
    grid[has] = 0.5 * (vs[s + (c - 1) // 2] + vs[s + c // 2])
    return grid.reshape(ny, nx), x_edges, y_edges


def _nice(x: float) -> float:
    """A 1-2-5 number close to x (x > 0)."""
    e = np.floor(np.log10(x))
    m = x / 10**e
    return float((1 if m < 1.5 else 2 if m < 3.5 else 5 if m < 7.5 else 10) * 10**e)


def _is_check(role) -> bool:
    if isinstance(role, (bool, np.bool_)):
        return bool(role)
    return str(role).strip().lower() in ("check", "chk", "checkpoint", "check point", "cp")


def _plain_axes(ax):
    """Full coordinates on plan axes (UTM values, no offset notation)."""
    ax.ticklabel_format(useOffset=False, style="plain")


def plot_residual_field(pixels, residuals, width, height, path, bins=(8, 6)) -> Path:
    """Mean residual vector per sensor bin (arrows) over the per-bin RMS (colour), in px.

    residuals are observed - projected. A systematic pattern means unmodelled distortion.
    Bins with fewer than 5 observations are blank. Image axes: x right, y down.
    """
    plt = _plt()
    mean, rms, count = bin_residuals(pixels, residuals, width, height, bins)
    ny, nx = rms.shape
    sparse = count < _MIN_BIN_OBS
    mean = np.where(sparse[..., None], np.nan, mean)
    rms = np.ma.masked_invalid(np.where(sparse, np.nan, rms))
    xe = np.linspace(0, width, nx + 1)
    ye = np.linspace(0, height, ny + 1)
    fig, ax = plt.subplots(figsize=(7.5, 7.5 * height / width * 0.9 + 1.0))
    vmax = float(rms.max()) if rms.count() else 1.0
    im = ax.pcolormesh(xe, ye, rms, cmap="viridis", vmin=0, vmax=max(vmax, 1e-9), shading="flat")
    fig.colorbar(im, ax=ax, shrink=0.85, label="RMS of residuals per bin (px)")
    length = np.hypot(mean[..., 0], mean[..., 1])
    longest = float(np.nanmax(length)) if np.any(np.isfinite(length)) else 0.0
    binw = min(width / nx, height / ny)
    xc, yc = np.meshgrid(0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1]))
    if longest > 0:
        scale = longest / (0.9 * binw)  # px of residual per px of image: longest ~ one bin
        q = ax.quiver(xc, yc, mean[..., 0], mean[..., 1], angles="xy", scale_units="xy",
                      scale=scale, color="w", edgecolor="k", linewidth=0.5, width=0.006,
                      pivot="middle")
        key = _nice(longest)
        ax.quiverkey(q, 0.97, -0.1, key, f"{key:g} px", labelpos="W", coordinates="axes",
                     color="k")
        scale_txt = f"longest arrow {longest:.3g} px ~ one bin"
    else:
        scale_txt = "no residual vectors"
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)  # y down, as in the image
    ax.set_aspect("equal")
    ax.set_xlabel("image x (px)")
    ax.set_ylabel("image y (px)")
    n_used = int(count.sum())
    ax.set_title(f"Mean residual (observed - projected) per {nx} x {ny} bin, {n_used} obs\n"
                 f"{scale_txt}; bins with < {_MIN_BIN_OBS} obs blank", fontsize=9)
    return _save(fig, path)


def plot_per_image_rms(names, rms_px, num_obs, path) -> Path:
    """Horizontal bars of reprojection RMS per image (sorted, worst on top), observations
    annotated, dashed line at the median over all images."""
    plt = _plt()
    names = [str(n) for n in names]
    rms = np.asarray(rms_px, np.float64).reshape(-1)
    nobs = np.asarray(num_obs).reshape(-1)
    if not (len(names) == len(rms) == len(nobs)):
        raise ValueError(f"plot_per_image_rms(names, rms_px, num_obs) need equal lengths, got "
                         f"{len(names)}, {len(rms)}, {len(nobs)}.")
    n_all = len(rms)
    key = np.where(np.isfinite(rms), rms, -np.inf)
    order = np.argsort(key, kind="stable")  # ascending: barh draws the first at the bottom
    shown = order[-_MAX_BARS:]
    fig, ax = plt.subplots(figsize=(7.5, min(0.17 * len(shown) + 1.6, 22)))
    y = np.arange(len(shown))
    vals = np.nan_to_num(rms[shown], nan=0.0)
    ax.barh(y, vals, height=0.75, color="tab:blue", label="RMS per image")
    med = float(np.nanmedian(rms)) if np.any(np.isfinite(rms)) else np.nan
    if np.isfinite(med):
        ax.axvline(med, color="k", ls="--", lw=1, label=f"median {med:.3g} px")
    top = float(np.max(vals)) if len(vals) else 1.0
    fs = 7 if len(shown) <= 40 else 5
    for yi, i in zip(y, shown):
        ax.text(np.nan_to_num(rms[i]) + 0.01 * top, yi, f"{int(nobs[i])} obs", va="center",
                fontsize=fs)
    ax.set_yticks(y)
    ax.set_yticklabels([names[i] for i in shown], fontsize=fs)
    ax.set_ylim(-0.6, len(shown) - 0.4)
    ax.set_xlim(0, 1.15 * top if top > 0 else 1.0)
    ax.set_xlabel("reprojection RMS (px)")
    ax.set_ylabel("image")
    extra = f" (worst {len(shown)} of {n_all} shown)" if len(shown) < n_all else ""
    ax.set_title(f"Reprojection RMS per image{extra}", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def plot_correlation_matrix(names, corr, path, warn_at=0.9) -> Path:
    """The correlation matrix of the intrinsics (-1..1), values in the cells, off-diagonal
    |r| >= warn_at outlined."""
    plt = _plt()
    from matplotlib.patches import Rectangle

    names = [str(n) for n in names]
    c = np.asarray(corr, np.float64)
    k = len(names)
    if c.shape != (k, k):
        raise ValueError(f"plot_correlation_matrix(names, corr) need corr of shape ({k}, {k}), "
                         f"got {c.shape}.")
    size = max(4.0, 0.55 * k + 2.0)
    fig, ax = plt.subplots(figsize=(size + 1.0, size))
    im = ax.imshow(np.ma.masked_invalid(c), cmap="RdBu_r", vmin=-1, vmax=1)
    fig.colorbar(im, ax=ax, shrink=0.8, label="correlation coefficient r")
    fs = 8 if k <= 10 else 6
    n_warn = 0
    for i in range(k):
        for j in range(k):
            r = c[i, j]
            if not np.isfinite(r):
                ax.text(j, i, "-", ha="center", va="center", fontsize=fs, color="0.4")
                continue
            ax.text(j, i, f"{r:.2f}", ha="center", va="center", fontsize=fs,
                    color="w" if abs(r) > 0.6 else "k")
            if i != j and abs(r) >= warn_at:
                n_warn += int(i < j)
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="gold", lw=2.5))
    ax.set_xticks(range(k))
    ax.set_xticklabels(names, rotation=45, ha="right", fontsize=fs)
    ax.set_yticks(range(k))
    ax.set_yticklabels(names, fontsize=fs)
    ax.set_xlabel("parameter")
    ax.set_ylabel("parameter")
    ax.set_title(f"Correlation of the intrinsics: {n_warn} pair{'s' if n_warn != 1 else ''} with |r| >= {warn_at:g} "
                 f"(outlined)", fontsize=10)
    return _save(fig, path)


def _draw_control(ax, xy, roles, names):
    """GCPs as triangles, check points as circles, with name labels."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    chk = np.array([_is_check(r) for r in roles], bool) if roles is not None \
        else np.zeros(len(xy), bool)
    if (~chk).any():
        ax.plot(xy[~chk, 0], xy[~chk, 1], "^", color="orange", mec="k", ms=9, ls="none",
                label=f"GCPs ({int((~chk).sum())})", zorder=5)
    if chk.any():
        ax.plot(xy[chk, 0], xy[chk, 1], "o", color="w", mec="k", ms=7, mew=1.5, ls="none",
                label=f"check points ({int(chk.sum())})", zorder=5)
    if names is not None:
        for (x, y), nm in zip(xy, names):
            ax.annotate(str(nm), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7,
                        zorder=6)


def plot_overlap_map(points_xy, images_per_point, camera_xy, path, control_xy=None,
                     control_roles=None, control_names=None, cell_m=None) -> Path:
    """Overlap map: per ground cell the median number of images seeing its tie points,
    camera positions, GCPs (triangles) and check points (circles) on top."""
    plt = _plt()
    pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
    cnt = np.asarray(images_per_point, np.float64).reshape(-1)
    cam = np.asarray(camera_xy, np.float64).reshape(-1, 2)
    cell = float(cell_m) if cell_m is not None else default_cell_m(pts)
    grid, xe, ye = grid_median(pts, cnt, cell)
    fig, ax = plt.subplots(figsize=(8, 7))
    g = np.ma.masked_invalid(grid)
    vmax = max(5.0, float(np.ceil(np.nanpercentile(grid, 98)))) if g.count() else 5.0
    im = ax.pcolormesh(xe, ye, g, cmap="RdYlGn", vmin=1, vmax=vmax, shading="flat")
    fig.colorbar(im, ax=ax, shrink=0.85, label="images per ground point",
                 extend="max" if g.count() and float(g.max()) > vmax else "neither")
    if len(cam):
        ax.plot(cam[:, 0], cam[:, 1], ".", color="k", ms=3, ls="none",
                label=f"camera positions ({len(cam)})")
    if control_xy is not None and len(np.asarray(control_xy).reshape(-1, 2)):
        _draw_control(ax, control_xy, control_roles, control_names)
    ax.set_aspect("equal")
    _plain_axes(ax)
    ax.set_xlabel("Easting (m)")
    ax.set_ylabel("Northing (m)")
    ax.set_title(f"Overlap: median images per tie point in {cell:.3g} m cells "
                 f"({len(pts)} points)", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper right", framealpha=0.85)
    return _save(fig, path)


def _len_txt(x: float) -> str:
    """A length in mm below 0.1 m, else in m."""
    if not np.isfinite(x):
        return "n/a"
    return f"{1000 * x:.3g} mm" if abs(x) < 0.1 else f"{x:.3g} m"


def _plan_residuals(ax, xy, d, what):
    """Plan axes with horizontal residual arrows (the longest ~1/8 of the extent, with a key
    in mm or m) drawn over the markers. Returns (longest horizontal, |dZ| max, colour limit)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    d = np.asarray(d, np.float64).reshape(-1, 3)
    if len(xy) != len(d):
        raise ValueError(f"{what}: positions and residuals need equal lengths, got {len(xy)} "
                         f"and {len(d)}.")
    h = np.hypot(d[:, 0], d[:, 1])
    longest = float(np.nanmax(h)) if np.any(np.isfinite(h)) else 0.0
    span = float(np.nanmax(np.nanmax(xy, 0) - np.nanmin(xy, 0))) if len(xy) > 1 else 0.0
    span = span if span > 0 else max(10 * longest, 1.0)
    dz_max = float(np.nanmax(np.abs(d[:, 2]))) if np.any(np.isfinite(d[:, 2])) else 0.0
    if len(xy):
        lo, hi = np.nanmin(xy, 0), np.nanmax(xy, 0)
        pad = 0.12 * span
        ax.update_datalim([lo - pad, hi + pad])  # never a zero extent (quiverkey divides by it)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)  # limits before quiver, which scales in them
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    _plain_axes(ax)
    ax.set_xlabel("Easting (m)")
    ax.set_ylabel("Northing (m)")
    if longest > 0:
        q = ax.quiver(xy[:, 0], xy[:, 1], d[:, 0], d[:, 1], angles="xy", scale_units="xy",
                      scale=longest / (span / 8), color="k", width=0.004, zorder=6)
        key = _nice(longest)
        ax.quiverkey(q, 0.97, -0.12, key, f"horizontal residual {_len_txt(key)}", labelpos="W",
                     coordinates="axes", fontproperties={"size": 7})
    return longest, dz_max, (dz_max if dz_max > 0 else 1e-3)


def plot_control_residuals(names, roles, xy, dxyz, path) -> Path:
    """Control points in plan: horizontal residual arrows (scaled, key in mm or m), dZ as
    marker colour (symmetric, m); GCPs triangles, 2-D GCPs (no surveyed height, no dZ) grey
    squares, check points circles, points rejected by data snooping red crosses (their
    residual from their remaining rays, never a fitted one); names labelled."""
    plt = _plt()
    from matplotlib.lines import Line2D

    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    d = np.asarray(dxyz, np.float64).reshape(-1, 3)
    roles = [str(r).strip().lower() for r in roles]
    kind = np.array(["check" if _is_check(r) else r if r in ("2d", "rejected") else "gcp"
                     for r in roles])
    if not (len(names) == len(kind) == len(xy)):
        raise ValueError(f"plot_control_residuals(names, roles, xy) need equal lengths, got "
                         f"{len(names)}, {len(kind)}, {len(xy)}.")
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    shown = np.where(np.isfinite(d), d, 0.0)
    shown[kind == "rejected"] = 0.0  # a blunder's metres would dwarf every other arrow
    longest, dz_max, lim = _plan_residuals(ax, xy, shown, "plot_control_residuals")
    sc, handles = None, []
    for k, marker, label in (("gcp", "^", "GCPs"), ("check", "o", "check points")):
        sel = kind == k
        if sel.any():
            sc = ax.scatter(xy[sel, 0], xy[sel, 1], c=shown[sel, 2], cmap="RdBu_r", vmin=-lim,
                            vmax=lim, marker=marker, s=90, edgecolors="k", zorder=4)
            handles.append(Line2D([], [], marker=marker, ls="none", mfc="0.85", mec="k", ms=8,
                                  label=f"{label} ({int(sel.sum())})"))
    for k, marker, col, label in (("2d", "s", "0.6", "2-D GCPs, no dZ"),
                                  ("rejected", "X", "red", "rejected (blunder)")):
        sel = kind == k
        if sel.any():
            ax.scatter(xy[sel, 0], xy[sel, 1], color=col, marker=marker, s=110,
                       edgecolors="k", zorder=5)
            handles.append(Line2D([], [], marker=marker, ls="none", mfc=col, mec="k", ms=8,
                                  label=f"{label} ({int(sel.sum())})"))
    if sc is not None:
        fig.colorbar(sc, ax=ax, shrink=0.85, label="dZ residual, estimated - surveyed (m)")
    for (x, y), nm in zip(xy, names):
        ax.annotate(str(nm), (x, y), xytext=(6, 6), textcoords="offset points", fontsize=7,
                    zorder=7)
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="lower right", framealpha=0.85)
    else:
        ax.text(0.5, 0.5, "no control points", ha="center", va="center", transform=ax.transAxes)
    ax.set_title(f"Control-point residuals (estimated - surveyed), {len(xy)} points\n"
                 f"longest horizontal {_len_txt(longest)}, |dZ| up to {_len_txt(dz_max)}"
                 + ("\nrejected points: no arrow (their blunder would dwarf the others)"
                    if (kind == "rejected").any() else ""), fontsize=9)
    return _save(fig, path)


def plot_position_residuals(camera_xy, d_xyz, path) -> Path:
    """Camera-position residuals against their priors (adjusted - prior): horizontal arrows
    (scaled, key in mm or m) and dZ as marker colour (symmetric, m)."""
    plt = _plt()
    xy = np.asarray(camera_xy, np.float64).reshape(-1, 2)
    d = np.asarray(d_xyz, np.float64).reshape(-1, 3)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    longest, dz_max, lim = _plan_residuals(ax, xy, d, "plot_position_residuals")
    if len(xy):
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=d[:, 2], cmap="RdBu_r", vmin=-lim, vmax=lim,
                        s=18 if len(xy) > 200 else 30, edgecolors="k", linewidths=0.4,
                        zorder=2)
        fig.colorbar(sc, ax=ax, shrink=0.85, label="dZ, adjusted - prior (m)")
        from matplotlib.lines import Line2D

        ax.legend(handles=[Line2D([], [], marker="o", ls="none", mfc="0.85", mec="k", ms=5,
                                  label=f"camera positions ({len(xy)})")],
                  fontsize=7, loc="lower right", framealpha=0.85)
    else:
        ax.text(0.5, 0.5, "no camera positions", ha="center", va="center",
                transform=ax.transAxes)
    h = np.hypot(d[:, 0], d[:, 1])
    rms_h = float(np.sqrt(np.nanmean(h**2))) if np.any(np.isfinite(h)) else np.nan
    rms_z = float(np.sqrt(np.nanmean(d[:, 2] ** 2))) if np.any(np.isfinite(d[:, 2])) else np.nan
    ax.set_title(f"Camera positions: adjusted - prior, {len(xy)} images\n"
                 f"RMS horizontal {_len_txt(rms_h)}, RMS dZ {_len_txt(rms_z)}", fontsize=9)
    return _save(fig, path)


def plot_pose_precision(camera_xy, sigma_xyz, path) -> Path:
    """Posterior precision of the projection centres in plan: left the horizontal sigma
    sqrt(sx^2 + sy^2), right the height sigma sz, as marker colour (m); held poses (NaN) grey."""
    plt = _plt()
    xy = np.asarray(camera_xy, np.float64).reshape(-1, 2)
    sig = np.asarray(sigma_xyz, np.float64).reshape(-1, 3)
    if len(xy) != len(sig):
        raise ValueError(f"plot_pose_precision: {len(xy)} positions but {len(sig)} sigmas.")
    ok = np.all(np.isfinite(sig), axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    for ax, vals, what in ((axes[0], np.hypot(sig[:, 0], sig[:, 1]), "horizontal sigma (m)"),
                           (axes[1], sig[:, 2], "height sigma (m)")):
        ax.scatter(xy[~ok, 0], xy[~ok, 1], c="0.7", s=14, marker="s",
                   label=f"held ({int((~ok).sum())})")
        if ok.any():
            sc = ax.scatter(xy[ok, 0], xy[ok, 1], c=vals[ok], cmap="viridis", s=22,
                            edgecolors="k", linewidths=0.3, label=f"estimated ({int(ok.sum())})")
            fig.colorbar(sc, ax=ax, shrink=0.85, label=what)
            ax.set_title(f"{what[0].upper() + what[1:-4]}: median {_len_txt(np.median(vals[ok]))}, "
                         f"largest {_len_txt(np.max(vals[ok]))}", fontsize=9)
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc="lower right", framealpha=0.85)
    return _save(fig, path)


def plot_height_difference(xy, dz, path, title, cell_m=None) -> Path:
    """Height difference between two strategies at the tie points, gridded by cell median;
    symmetric diverging colours in m (mm when every |dz| < 0.1 m), contours if enough cells."""
    plt = _plt()
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    dz = np.asarray(dz, np.float64).reshape(-1)
    cell = float(cell_m) if cell_m is not None else default_cell_m(xy)
    grid, xe, ye = grid_median(xy, dz, cell)
    finite = np.isfinite(grid)
    big = float(np.nanmax(np.abs(dz))) if np.any(np.isfinite(dz)) else 0.0
    factor, unit = (1000.0, "mm") if big < 0.1 else (1.0, "m")
    g = grid * factor
    lim = float(np.nanmax(np.abs(g))) if finite.any() else 0.0
    lim = lim if lim > 0 else (1.0 if unit == "mm" else 1e-3)
    fig, ax = plt.subplots(figsize=(8, 7))
    im = ax.pcolormesh(xe, ye, np.ma.masked_invalid(g), cmap="RdBu_r", vmin=-lim, vmax=lim,
                       shading="flat")
    fig.colorbar(im, ax=ax, shrink=0.85, label=f"height difference ({unit})")
    ny, nx = g.shape
    if finite.sum() >= 16 and nx >= 3 and ny >= 3 and np.nanstd(g) > 0:
        xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
        levels = np.linspace(-lim, lim, 11)[1:-1]
        cs = ax.contour(xc, yc, np.ma.masked_invalid(g), levels=levels, colors="k",
                        linewidths=0.6)
        if len(cs.levels):
            ax.clabel(cs, fontsize=6, fmt=lambda v: f"{v:.3g}")
    ax.set_aspect("equal")
    _plain_axes(ax)
    ax.set_xlabel("Easting (m)")
    ax.set_ylabel("Northing (m)")
    med = float(np.nanmedian(dz)) * factor if np.any(np.isfinite(dz)) else np.nan
    ax.set_title(f"{title}\nmedian per {cell:.3g} m cell, {len(dz)} points, "
                 f"overall median {med:.3g} {unit}", fontsize=9)
    return _save(fig, path)


def _param_unit(name: str) -> str:
    n = name.lower()
    if n in ("f", "fx", "fy", "cx", "cy"):
        return "px"
    if n[:1] in ("k", "p") and n[1:].isdigit():
        return "dimensionless"
    return "model units"


def plot_strategy_intrinsics(strategies, names, values, sigmas, path) -> Path:
    """Intrinsics across strategies, one panel per parameter: value +- sigma per strategy;
    a NaN or zero sigma (parameter held) is drawn as a point labelled 'held'.

    values, sigmas: (n_strategies, n_params)."""
    plt = _plt()
    strategies = [str(s) for s in strategies]
    names = [str(n) for n in names]
    v = np.asarray(values, np.float64).reshape(len(strategies), len(names))
    s = np.asarray(sigmas, np.float64).reshape(len(strategies), len(names))
    k = len(names)
    cols = min(4, max(k, 1))
    rows = int(np.ceil(max(k, 1) / cols))
    w = max(2.6, 0.5 * len(strategies) + 1.4)
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, 2.9 * rows), squeeze=False)
    for ax in axes.ravel()[k:]:
        ax.axis("off")
    x = np.arange(len(strategies))
    for p, ax in enumerate(axes.ravel()[:k]):
        est = np.isfinite(v[:, p]) & np.isfinite(s[:, p]) & (s[:, p] > 0)
        held = np.isfinite(v[:, p]) & ~est
        if est.any():
            ax.errorbar(x[est], v[est, p], yerr=s[est, p], fmt="o", color="tab:blue", ms=5,
                        capsize=3, label="estimate +- sigma")
        if held.any():
            ax.plot(x[held], v[held, p], "s", mfc="w", mec="0.3", ms=5, ls="none",
                    label="held")
            for xi in x[held]:
                ax.annotate("held", (xi, v[xi, p]), xytext=(0, 6), textcoords="offset points",
                            ha="center", fontsize=6, color="0.3")
        for xi in x[~np.isfinite(v[:, p])]:
            ax.annotate("n/a", (xi, 0.5), xycoords=("data", "axes fraction"), ha="center",
                        fontsize=6, color="0.5")
        ax.set_xticks(x)
        ax.set_xticklabels(strategies, rotation=35, ha="right", fontsize=7)
        ax.set_xlim(-0.5, len(strategies) - 0.5)
        ax.margins(y=0.18)  # room for the 'held' labels
        ax.set_ylabel(f"{names[p]} ({_param_unit(names[p])})", fontsize=8)
        ax.set_xlabel("strategy", fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
        ax.set_title(names[p], fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        if p == 0:
            ax.legend(fontsize=6, loc="best")
    fig.suptitle("Intrinsics per strategy (error bars: +-1 posterior sigma)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_check_errors(strategies, rmse_xyz, path) -> Path:
    """Grouped bars of check-point RMSE in X, Y and Z (m) per strategy; NaN -> 'n/a'."""
    plt = _plt()
    strategies = [str(s) for s in strategies]
    r = np.asarray(rmse_xyz, np.float64).reshape(len(strategies), 3)
    x = np.arange(len(strategies))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(strategies) + 2.0), 4.2))
    top = float(np.nanmax(r)) if np.any(np.isfinite(r)) else 1.0
    top = top if top > 0 else 1.0
    for k, (axis, colour) in enumerate(zip("XYZ", ("tab:blue", "tab:green", "tab:red"))):
        xs = x + (k - 1) * 0.27
        vals = r[:, k]
        ax.bar(xs, np.nan_to_num(vals), 0.27, color=colour, label=f"{axis} RMSE")
        for xi, val in zip(xs, vals):
            txt = f"{val:.3f}" if np.isfinite(val) else "n/a"
            ax.text(xi, (val if np.isfinite(val) else 0) + 0.01 * top, txt, ha="center",
                    va="bottom", fontsize=6, rotation=90)
    ax.set_xticks(x)
    ax.set_xticklabels(strategies, rotation=30, ha="right", fontsize=8)
    ax.set_ylim(0, 1.25 * top)
    ax.set_ylabel("check-point RMSE (m)")
    ax.set_xlabel("strategy")
    ax.set_title("Check-point RMSE per strategy (X, Y, Z)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)
