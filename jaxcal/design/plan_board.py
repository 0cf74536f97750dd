"""Board size and sensor coverage of a calibration plan: the board the field of view and working
distance call for, and where on the sensor the planned views put corners.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from ..calib.checkerboard import Board
from ..camera import get_model
from .plan_poses import _project_all

if TYPE_CHECKING:
    from .calibration_plan import CalibrationPlan

def board_recommendation(plan_or_camera, board: Board, distance: tuple[float, float]) -> dict:
    """The board size the field of view and working distance call for: its longer side 20-60 %
    of the image's footprint (at the far distance >= 20 %, at the near one <= 60 %), the
    recommended size between, and the square that gives with the board's corner count."""
    model, params, width, height = (plan_or_camera.model, plan_or_camera.params, plan_or_camera.width,
                                    plan_or_camera.height)
    m = get_model(model)
    f = float(params[m.index(m.focal_names[0])])
    near, far = distance
    foot_near = (near * width / f, near * height / f)
    foot_far = (far * width / f, far * height / f)
    obj = board.object_points()
    ext = obj.max(0)[:2] - obj.min(0)[:2]
    if board.pattern in ("chessboard", "charuco"):  # the printed squares reach a square beyond
        ext = ext + 2 * board.square_m
    else:
        ext = ext + board.square_m
    long_side = float(max(ext))
    n_long = long_side / board.square_m
    # the board's long side along the image's long side
    lo = 0.2 * max(foot_far)
    hi = 0.6 * max(foot_near)
    rec = math.sqrt(lo * hi) if lo <= hi else 0.5 * (lo + hi)
    square = rec / n_long
    frac = (long_side / max(foot_near), long_side / max(foot_far))
    square_px_far = board.square_m * f / far
    out = dict(board_long_side_m=long_side, fraction_of_image=dict(near=frac[0], far=frac[1]),
               recommended_long_side_m=dict(min=lo, max=hi, suggested=rec),
               suggested_square_m=square, square_px_at_far=square_px_far, ok=bool(lo <= long_side <= hi),
               footprint_m=dict(near=list(foot_near), far=list(foot_far)))
    notes = []
    if lo > hi:
        notes.append(f"the distance range {near:g}-{far:g} m is too wide for one board (20 % at far needs "
                     f"{lo:.3f} m, 60 % at near allows {hi:.3f} m): plan two sessions or narrow --distance")
    elif long_side < lo:
        notes.append(f"the board ({long_side:.3f} m) covers only {100 * frac[1]:.0f} % of the image at "
                     f"{far:g} m (< 20 %): use a board of ~{rec:.3f} m (square ~{1000 * square:.1f} mm)")
    elif long_side > hi:
        notes.append(f"the board ({long_side:.3f} m) covers {100 * frac[0]:.0f} % of the image at {near:g} m "
                     f"(> 60 %): use a board of ~{rec:.3f} m (square ~{1000 * square:.1f} mm)")
    if square_px_far < 15:
        notes.append(f"a square is {square_px_far:.1f} px at {far:g} m: corners below ~15 px per square are "
                     f"hard to detect; use larger squares")
    out["notes"] = notes
    sq_mm = round(2 * 1000 * square) / 2
    if board.pattern in ("chessboard", "charuco"):
        cmd = (f"jaxcal target --pattern {board.pattern} --squares {board.cols + 1}x{board.rows + 1} "
               f"--square {sq_mm:g}")
        if board.pattern == "charuco":
            ratio = (board.marker_m or 0.75 * board.square_m) / board.square_m
            cmd += f" --marker {round(2 * sq_mm * ratio) / 2:g} --dictionary {board.dictionary or 'DICT_6X6_250'}"
    else:
        cmd = f"jaxcal target --pattern {board.pattern} --squares {board.cols}x{board.rows} --square {sq_mm:g}"
    out["target_command"] = cmd + " --out board.svg"
    return out


def coverage(plan: CalibrationPlan, nx: int = 32, ny: int = 24) -> np.ndarray:
    """(ny, nx) corner counts over the frame for all planned views."""
    uv = plan.pixels().reshape(-1, 2)
    H, _, _ = np.histogram2d(uv[:, 1], uv[:, 0], bins=(ny, nx), range=((-0.5, plan.height - 0.5),
                                                                       (-0.5, plan.width - 0.5)))
    return H


def write_coverage_png(plan: CalibrationPlan, path, next_best=None) -> None:
    """Corner density over the sensor (counts per cell) with each board's outline; the
    next-best pose's outline dashed."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    H = coverage(plan)
    fig, ax = plt.subplots(figsize=(8, 8 * plan.height / plan.width + 0.8), dpi=100)
    im = ax.imshow(H, extent=(-0.5, plan.width - 0.5, plan.height - 0.5, -0.5), cmap="viridis",
                   interpolation="nearest")
    fig.colorbar(im, ax=ax, label="corners per cell", shrink=0.8)
    uv = plan.pixels()
    b = plan.board
    ring = [0, b.cols - 1, b.num_points - 1, b.num_points - b.cols, 0]
    for v in range(plan.num_views):
        ax.plot(uv[v, ring, 0], uv[v, ring, 1], "w-", lw=0.6, alpha=0.7)
    if next_best is not None:
        m = get_model(plan.model)
        p = np.asarray(_project_all(m, jnp.asarray(plan.params), jnp.asarray(next_best["R"][None]),
                                    jnp.asarray(next_best["t"][None]), jnp.asarray(b.object_points())))[0]
        ax.plot(p[ring, 0], p[ring, 1], "r--", lw=1.5, label=f"next best: {next_best['pose'].label}")
        ax.legend(loc="lower right", fontsize=8)
    empty = float(np.mean(coverage(plan, 8, 6) == 0))
    ax.set_title(f"sensor coverage: {plan.num_views} planned views, {100 * (1 - empty):.0f} % of an "
                 f"8x6 grid covered")
    ax.set_xlim(-0.5, plan.width - 0.5)
    ax.set_ylim(plan.height - 0.5, -0.5)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
