"""The real-block workflow timed against COLMAP's own bundle adjuster (issue 11 "Speed").

Run:  python -m benchmarks.real_block [--model DIR] [--repeats N]

Needs ../shared/data/uav_boruszyn_kap (28 kite-aerial images, ODM gcp_list.txt in EPSG:2180);
says so and exits 2 when it is missing. Without --model it first runs `jaxcal sfm` on the images
(default settings) into a temporary folder and reports its stage times. Then, on the same COLMAP
model:
- COLMAP's bundle adjuster (pycolmap / Ceres, 2 threads, settings of benchmarks/colmap.py);
- jaxcal's adjustment of the same model with the same settings (benchmarks/colmap.run_jaxcal);
- the product's job: jaxcal's block adjustment with the GCPs (Cauchy 2 px on the tie points,
  all intrinsics, covariance, variance components and data snooping), cold (compile included)
  and warm, with the LM steps of each of its solves;
- `compare` (every strategy with leave-one-out over the GCPs), wall time and compile count.
Results: benchmarks/results/real-block-<date>.json and a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "uav_boruszyn_kap"
RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, help="a COLMAP model of the block (default: run jaxcal sfm)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    if not (DATA / "images").is_dir():
        print(f"benchmarks.real_block: {DATA} is missing; it needs the shared Boruszyn data.", file=sys.stderr)
        return 2
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxcal import ba
    from jaxcal.workflows.compare import compare_block
    from jaxcal.workflows.block import adjust_block, load_block

    from .colmap import run_ceres, run_jaxcal

    tmp = Path(tempfile.mkdtemp(prefix="jaxcal-real-block-"))
    out = {"date": datetime.date.today().isoformat(), "data": str(DATA)}
    model = args.model
    if model is None:
        from jaxcal.workflows.sfm import sfm

        (tmp / "sfm").mkdir()
        rep = sfm(DATA / "images", tmp / "sfm", adjust=False)
        out["sfm_stage_times_s"] = rep["time_s"]
        model = Path(rep["colmap_model"])
    out["model"] = str(model)
    out["colmap_ba"] = run_ceres(model, args.repeats)
    out["jaxcal_same_settings"] = run_jaxcal(model, args.repeats)
    gcp = DATA / "gcp_list.txt"
    t0 = time.perf_counter()
    n0 = ba.num_compiled()
    block = load_block(model, gcp=gcp)
    t_load = time.perf_counter() - t0
    cold = adjust_block(block)
    warm = [adjust_block(block) for _ in range(args.repeats)]
    s = cold["run"].result.summary
    out["jaxcal_block_with_gcps"] = {
        "load_s": t_load, "cold_wall_s": cold["times"]["adjustment"], "compile_s": s.compile_time_s,
        "warm_wall_s": min(w["times"]["adjustment"] for w in warm),
        "solve_s": min(w["run"].result.summary.solve_time_s for w in warm),
        "covariance_s": min(w["run"].result.summary.covariance_time_s for w in warm),
        "iterations": s.iterations, "termination": s.termination, "compiles": ba.num_compiled() - n0,
        "lm_steps_per_solve": list(cold["estimation"].steps),
        "max_lm_steps_per_solve": max(cold["estimation"].steps),
        "variance_components": [c.to_json() for c in cold["estimation"].components],
        "rejections": [r.reason for r in cold["estimation"].rejections]}
    t0 = time.perf_counter()
    n0 = ba.num_compiled()
    cmp = compare_block(model, tmp / "compare", gcp=gcp)
    out["compare"] = {"wall_s": time.perf_counter() - t0, "strategies": len(cmp["strategies"]),
                      "compiles": ba.num_compiled() - n0,
                      "runs": sum(1 + (s_["num_checks"] if s_["check_source"] == "leave-one-out" else 0)
                                  for s_ in cmp["strategies"])}
    c, j, b = out["colmap_ba"], out["jaxcal_same_settings"], out["jaxcal_block_with_gcps"]
    rows = [
        "| run | time s | iterations | ratio to COLMAP BA |", "|---|---|---|---|",
        f"| COLMAP bundle adjuster (Ceres, 2 threads) | {c['solve_s']:.2f} | {c['iterations']} | 1.00 |",
        f"| jaxcal, same settings (solve) | {j['solve_s']:.2f} | {j['iterations']} | {j['solve_s'] / c['solve_s']:.2f} |",
        f"| jaxcal block with GCPs, warm (incl. covariance, report numbers) | {b['warm_wall_s']:.2f} | "
        f"{sum(b['lm_steps_per_solve'])} in {len(b['lm_steps_per_solve'])} solves (max {b['max_lm_steps_per_solve']}) | "
        f"{b['warm_wall_s'] / c['solve_s']:.2f} |",
        f"| jaxcal block with GCPs, cold (compile {b['compile_s']:.1f} s) | {b['cold_wall_s']:.2f} | | "
        f"{b['cold_wall_s'] / c['solve_s']:.2f} |",
        f"| compare: {out['compare']['strategies']} strategies, {out['compare']['runs']} adjustments, "
        f"{out['compare']['compiles']} compiles | {out['compare']['wall_s']:.1f} | | "
        f"{out['compare']['wall_s'] / b['cold_wall_s']:.1f}x one cold block adjustment |"]
    out["table"] = "\n".join(rows)
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"real-block-{out['date']}.json"
    path.write_text(json.dumps(out, indent=2, default=float) + "\n")
    print(out["table"])
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
