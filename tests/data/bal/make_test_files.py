"""Regenerate tiny.txt and synthetic-10.txt (run from the repository root:
`python tests/data/bal/make_test_files.py`). Numpy only; deterministic."""

from pathlib import Path

import numpy as np

from benchmarks.synthetic_bal import make_synthetic_bal, snavely_project

HERE = Path(__file__).parent


def _write(path, cams, pts, ci, pi, px, one_per_line=True):
    with open(path, "w") as f:
        f.write(f"{len(cams)} {len(pts)} {len(px)}\n")
        for c, p, (x, y) in zip(ci, pi, px):
            f.write(f"{c} {p}     {x:.6e} {y:.6e}\n")  # Ladybug's layout
        for row in list(cams) + list(pts):
            if one_per_line:
                f.write("".join(f"{v:.16e}\n" for v in row))
            else:
                f.write(" ".join(f"{v:.16e}" for v in row) + "\n")


def main():
    # tiny.txt: 3 cameras, 4 points, 10 observations, hand-placed, one value per line.
    cams = np.array([
        [0.01, -0.02, 0.005, 0.0, 0.0, -10.0, 500.0, 0.01, -0.001],
        [-0.015, 0.01, 0.02, -1.0, 0.2, -10.5, 480.0, -0.02, 0.002],
        [0.02, 0.03, -0.01, -2.0, -0.1, -9.5, 520.0, 0.0, 0.0],
    ])
    pts = np.array([[0.5, 0.3, 0.2], [1.2, -0.4, -0.5], [1.8, 0.8, 0.1], [0.9, 0.0, 1.0]])
    ci = np.array([0, 1, 0, 1, 2, 1, 2, 0, 1, 2])
    pi = np.array([0, 0, 1, 1, 1, 2, 2, 3, 3, 3])
    rng = np.random.default_rng(1)
    px = snavely_project(cams, pts, ci, pi) + rng.normal(0, 0.5, (len(ci), 2))
    _write(HERE / "tiny.txt", cams, pts, ci, pi, px)
    # synthetic-10.txt: a solvable block for the CLI test (10 cameras, 200 points, 700 obs).
    d = make_synthetic_bal(10, 200, 700, seed=3)
    _write(HERE / "synthetic-10.txt", d["cameras"], d["points"], d["camera_index"], d["point_index"],
           d["pixels"], one_per_line=False)


if __name__ == "__main__":
    main()
