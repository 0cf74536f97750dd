"""Figures for a planar-target calibration (matplotlib, Agg; every function writes one PNG).

Pixels are in OpenCV's convention (top-left pixel centre at (0, 0)); image y points down.
"""

from __future__ import annotations

import os

import numpy as np

from .calibrate import undistort_pixels


def _fig(w=6.4, h=4.8):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(figsize=(w, h), dpi=100)


def _frame(ax, width, height):
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")


def plot_coverage(result, path: str | os.PathLike) -> None:
    """All used corners over the frame, one colour per view (allcorners.png)."""
    plt, fig, ax = _fig()
    for v in result.views:
        ax.plot(v.pixels[:, 0], v.pixels[:, 1], ".", ms=3, alpha=0.8 if v.used else 0.25,
                label=v.image if len(result.views) <= 15 else None)
    _frame(ax, result.width, result.height)
    ax.set_title(f"Coverage: {sum(len(v.pixels) for v in result.used_views())} corners, "
                 f"{len(result.used_views())} views")
    if len(result.views) <= 15:
        ax.legend(fontsize=6, loc="upper right", ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_residual_vectors(result, path, scale: float | None = None) -> None:
    """Residual vectors (projected - observed) at each corner, magnified."""
    plt, fig, ax = _fig()
    pts = np.concatenate([v.pixels for v in result.used_views()])
    res = np.concatenate([v.residuals for v in result.used_views()])
    mag = np.linalg.norm(res, axis=1)
    if scale is None:
        scale = 0.05 * max(result.width, result.height) / max(np.percentile(mag, 95), 1e-9)
    # the image axes point down (v), and quiver's "xy" vectors are in data units, so a residual
    # (du, dv) is drawn as it is; arrows longer than the 99th percentile are drawn at that length
    cap = max(float(np.percentile(mag, 99)), 1e-12)
    shrink = np.minimum(1.0, cap / np.maximum(mag, 1e-300))[:, None]
    n_cap = int(np.sum(mag > cap))
    q = ax.quiver(pts[:, 0], pts[:, 1], res[:, 0] * shrink[:, 0] * scale, res[:, 1] * shrink[:, 0] * scale,
                  mag, angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.002)
    fig.colorbar(q, ax=ax, label="|residual| (px)")
    _frame(ax, result.width, result.height)
    ax.set_title(f"Residuals (projected - observed) x{scale:.0f}, RMS {result.rms_px:.3f} px"
                 + (f"; {n_cap} longest capped" if n_cap else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_distortion_field(result, path, n: int = 20) -> None:
    """Distortion displacement (distorted - ideal pinhole pixel) over the frame, with its
    magnitude as contours."""
    plt, fig, ax = _fig()
    u, v = np.meshgrid(np.linspace(0, result.width - 1, n), np.linspace(0, result.height - 1, n))
    pix = np.stack([u.ravel(), v.ravel()], -1)
    ideal = undistort_pixels(result.model, result.params, pix)
    d = pix - ideal
    mag = np.linalg.norm(d, axis=1).reshape(u.shape)
    cs = ax.contour(u, v, mag, levels=8, cmap="magma", linewidths=0.8)
    ax.clabel(cs, fontsize=6, fmt="%.0f")
    ok = np.all(np.isfinite(d), 1)
    # arrows from the ideal (undistorted pinhole) pixel to where the lens images it; image axes
    # point down and quiver's "xy" vectors are in data units, so (du, dv) is drawn as it is
    ax.quiver(ideal[ok, 0], ideal[ok, 1], d[ok, 0], d[ok, 1], angles="xy", scale_units="xy",
              scale=1, width=0.002, color="tab:blue")
    _frame(ax, result.width, result.height)
    ax.set_title(f"Distortion ({result.model}): arrows ideal -> distorted pixel, true length;\n"
                 f"contours = |displacement| (px)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_error_histogram(result, path) -> None:
    """Histogram of per-corner reprojection error magnitudes (px)."""
    plt, fig, ax = _fig(6.4, 3.6)
    mag = np.concatenate([np.linalg.norm(v.residuals, axis=1) for v in result.used_views()])
    ax.hist(mag, bins=40, color="tab:blue")
    ax.axvline(result.rms_px, color="k", ls="--", label=f"RMS {result.rms_px:.3f} px")
    ax.set_xlabel("reprojection error (px)")
    ax.set_ylabel("corners")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_per_image_rms(result, path) -> None:
    """Per-image RMS (px) with the outlier threshold (2x median)."""
    plt, fig, ax = _fig(6.4, 3.6)
    names = [v.image for v in result.views]
    rms = np.array([v.rms_px for v in result.views])
    colors = ["tab:red" if v.outlier else ("tab:blue" if v.used else "tab:gray") for v in result.views]
    ax.bar(range(len(rms)), rms, color=colors)
    ax.axhline(2 * np.median(rms), color="tab:red", ls="--", lw=1, label="2x median (outlier)")
    ax.set_xticks(range(len(rms)))
    ax.set_xticklabels(names, rotation=70, fontsize=6)
    ax.set_ylabel("RMS (px)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
