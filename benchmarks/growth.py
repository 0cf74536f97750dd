"""Cost growth: solve time against the number of images, jaxcal beside Ceres, on the nadir
UAV grids of benchmarks/uav_grid.py (uav-grid-250, -1000, -3000 of `bal.GENERATED`).

Run:  python -m benchmarks.growth [--problems NAME...] [--label L]
      python -m benchmarks.growth --from bal-growth-L.json   (refit and replot a run)

Runs `benchmarks.bal` on the grids with the jaxcal and Ceres solvers (each in its own
process, one solve each, no second cached-compile run) and writes its usual
benchmarks/results/bal-growth-<label>.json; then fits, per solver, the exponent p of
solve_s ~ c * images^p by least squares on log solve_s against log images, and plots both
solvers' times with their fits (log-log). Writes growth-<label>.json and growth-<label>.png
beside it. Run it alone on a quiet machine: the 3000-image grid takes minutes per solver.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
PROBLEMS = ("uav-grid-250", "uav-grid-1000", "uav-grid-3000")
SOLVERS = ("jaxcal", "ceres")


def fit_exponents(rows: list[dict]) -> dict[str, dict]:
    """{solver: {images, solve_s, exponent, coefficient}} from bal result rows: the least
    squares line through (log images, log solve_s) of the solver's successful runs."""
    out = {}
    for solver in SOLVERS:
        pts = sorted((int(r["num_cameras"]), float(r["solve_s"])) for r in rows
                     if r["solver"] == solver and r.get("status") == "ok")
        if len(pts) < 2:
            continue
        n, t = np.array(pts, float).T
        p, logc = np.polyfit(np.log(n), np.log(t), 1)
        out[solver] = {"images": n.astype(int).tolist(), "solve_s": t.tolist(),
                       "exponent": float(p), "coefficient_s": float(np.exp(logc))}
    return out


def plot(fits: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for solver, f in fits.items():
        n = np.array(f["images"], float)
        line = ax.loglog(n, f["solve_s"], "o", label=f"{solver} (measured)")[0]
        grid = np.geomspace(n.min(), n.max(), 50)
        ax.loglog(grid, f["coefficient_s"] * grid ** f["exponent"], "-",
                  color=line.get_color(), label=f"{solver} fit: images^{f['exponent']:.2f}")
    ax.set_xlabel("images in the block")
    ax.set_ylabel("solve time (s, compilation excluded)")
    ax.set_title("Solve time against block size, nadir UAV grids")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    ap.add_argument("--label", default=datetime.date.today().isoformat())
    ap.add_argument("--from", dest="source", type=Path, default=None,
                    help="a bal results JSON to fit and plot instead of running")
    args = ap.parse_args(argv)
    source = args.source
    if source is None:
        from . import bal

        rc = bal.main(["--problems", *args.problems, "--solvers", *SOLVERS,
                       "--no-cached-run", "--label", f"growth-{args.label}"])
        if rc:
            return rc
        source = RESULTS / f"bal-growth-{args.label}.json"
    d = json.loads(Path(source).read_text())
    fits = fit_exponents(d["rows"])
    if not fits:
        print(f"{source}: fewer than two successful sizes per solver; nothing to fit",
              file=sys.stderr)
        return 1
    png = RESULTS / f"growth-{args.label}.png"
    plot(fits, png)
    out = {"benchmark": "growth", "date": d["meta"]["date"], "source": Path(source).name,
           "command": "python -m benchmarks.growth " + " ".join(argv or sys.argv[1:]),
           "machine": {"host": d["meta"].get("host"), "cpu_count": d["meta"].get("cpu_count")},
           "fits": fits, "plot": png.name}
    path = RESULTS / f"growth-{args.label}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    for solver, f in fits.items():
        print(f"{solver}: solve time ~ images^{f['exponent']:.2f} "
              f"({', '.join(f'{n}: {t:.1f} s' for n, t in zip(f['images'], f['solve_s']))})")
    print(f"wrote {path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
