"""Write docs/benchmarks.md from benchmarks/results/*.json.

The page holds the latest result per problem and solver: jaxcal against Ceres (BAL and COLMAP
problems) and against OpenCV (calibration, rig, projection), with the ratio taken within one
run (a shared machine varies between runs more than the solvers differ), and the machine and
date each figure was measured on. Figures live only in the results JSON; this page is
generated from them, so it is rebuilt, never edited.

Usage: python -m benchmarks.make_docs [--results DIR] [--out FILE] [--check]
  --check: exit 1 (writing nothing) when the page on disk differs from a fresh generation.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PAGE = ROOT / "docs" / "benchmarks.md"

# benchmarks whose results hold no jaxcal-against-peer timing: listed, not tabulated
UNTABULATED = {
    "cholmod": "CHOLMOD (sparsax) against jaxcal's host sparse Cholesky on reduced camera systems (no Ceres)",
    "compile_memory": "compile memory of XLA programs (no peer)",
    "control_statistics": "Monte Carlo of variance components and data snooping (no peer)",
    "demo_workers": "jaxcal demo with worker processes against its serial run, cold and warm compilation cache, with the serial run's CPU time over the cores as the floor (jaxcal only)",
    "design": "gradient design against a grid search (no peer timing)",
    "device": "device suite (jaxcal only)",
    "growth": "solve time against images, jaxcal and Ceres, with the fitted exponents (the bal rows it came from are tabulated above)",
    "handeye": "accuracy against OpenCV's closed forms (no timing)",
    "hang_repro": "in-process XLA:CPU hang hunt: iterations run, hung or not (no peer)",
    "linear_solver_costs": "rate constants of jaxcal.ba.solver_cost, fitted to timed factorisations (no peer)",
    "linear_solver_overheads": "per-call and per-entry constants of jaxcal.ba.solver_cost, fitted to timed solves (no peer)",
    "pcg_iterations": "PCG iterations per LM step against the camera graph's diameter: the fit of solver_cost.PCG_ITERATIONS_PER_HOP (no peer)",
    "plan_calibration": "predicted against Monte Carlo sigmas (no peer)",
    "sharding": "sharded against one-device solve (jaxcal only)",
    "sim_montecarlo": "batched Monte Carlo against a loop of solves (jaxcal only)",
    "suite_loop": "test folders run again and again, each run in one pytest process: how many passed without a hang or crash (no peer)",
    "turntable": "axis accuracy against a circle-fit baseline (no timing)",
}


def _date(value) -> dt.datetime:
    """A sortable UTC datetime from the JSON's ISO date (a date alone is taken at midnight)."""
    d = dt.datetime.fromisoformat(str(value))
    return d.replace(tzinfo=dt.timezone.utc) if d.tzinfo is None else d.astimezone(dt.timezone.utc)


def _show_date(value) -> str:
    text = str(value)
    if len(text) <= 10:
        return text
    return _date(text).strftime("%Y-%m-%d %H:%M UTC")


def _num(x, fmt: str = ".3g") -> str:
    return "-" if x is None else format(x, fmt)


def _sec(x) -> str:
    """Seconds to three significant digits (1.00, 0.0497, 125)."""
    if x is None:
        return "-"
    return f"{x:.0f}" if x >= 100 else format(x, "#.3g").rstrip(".")


def _ratio(x) -> str:
    if x is None:
        return "-"
    return f"{x:.2f}" if x >= 0.1 else f"{x:.2g}"


def _machine(d: dict) -> str:
    """The machine as the JSON names it, with its CPU count where recorded."""
    name = d.get("machine") or d.get("platform") or d.get("host") or "-"
    cpus = d.get("cpu_count")
    return f"{name}, {cpus} CPUs" if cpus else str(name)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _latest(entries: dict, key, when, item) -> None:
    """Keep in `entries[key]` the item with the latest (date, file name)."""
    if key not in entries or when > entries[key][0]:
        entries[key] = (when, item)


# ----------------------------------------------------------------------------- schemas


def bal_rows(files: list[tuple[str, dict]]) -> list[str]:
    """BAL suite ({"meta", "rows"}): one row per problem and solver, its latest run."""
    latest: dict = {}
    for name, d in files:
        meta = d["meta"]
        for r in d["rows"]:
            if r.get("status") != "ok":
                continue
            _latest(latest, (r["problem"], r["solver"]), (_date(meta["date"]), name), (name, meta, r))
    order = sorted(latest, key=lambda k: (latest[k][1][2].get("num_observations", 0), k[0],
                                          ("jaxcal", "ceres", "scipy").index(k[1])
                                          if k[1] in ("jaxcal", "ceres", "scipy") else 9))
    rows = []
    for key in order:
        name, meta, r = latest[key][1]
        size = f"{r['num_cameras']} / {r['num_points']} / {r['num_observations']}"
        is_ceres = r["solver"] == "ceres"
        rows.append([r["problem"], size, r["solver"], _sec(r["solve_s"]), str(r["iterations"]),
                     _num(r.get("peak_rss_mb"), ".0f"),
                     "-" if is_ceres else _ratio(r.get("solve_time_ratio_vs_ceres")),
                     "-" if is_ceres else _ratio(r.get("peak_rss_ratio_vs_ceres")),
                     "-" if is_ceres else _num(r.get("final_cost_rel_vs_ceres"), ".1e"),
                     _show_date(meta["date"]), _machine(meta), f"`{name}`"])
    head = ["problem", "cameras / points / obs", "solver", "solve s", "iterations", "peak RSS MiB",
            "solve / Ceres", "RSS / Ceres", "cost vs Ceres (rel.)", "date", "machine", "results"]
    return _table(head, rows)


def colmap_rows(files: list[tuple[str, dict]], real_blocks: list[tuple[str, dict]]) -> list[str]:
    """COLMAP models ({"results": [...]}) and real blocks: jaxcal against pycolmap's Ceres BA."""
    latest: dict = {}
    for name, d in files:
        for r in d["results"]:
            item = (name, d, r["problem"], r["sizes"], r["jaxcal"], r["ceres"],
                    r.get("time_ratio_jaxcal_over_ceres"), r.get("final_cost_rel_diff"))
            _latest(latest, r["problem"], (_date(d["date"]), name), item)
    for name, d in real_blocks:
        jx, cb = d["jaxcal_same_settings"], d["colmap_ba"]
        problem = "real block " + Path(str(d.get("data", "?"))).name
        rel = (jx["final_cost"] - cb["final_cost"]) / cb["final_cost"]
        item = (name, d, problem, jx.get("sizes", {}), jx, cb, jx["solve_s"] / cb["solve_s"], rel)
        _latest(latest, problem, (_date(d["date"]), name), item)
    rows = []
    for key in sorted(latest, key=lambda k: (latest[k][1][3].get("n_obs", 0), k)):
        name, d, problem, sizes, jx, cb, ratio, rel = latest[key][1]
        size = f"{sizes.get('n_img', '-')} / {sizes.get('n_pt', '-')} / {sizes.get('n_obs', '-')}"
        rows.append([problem, size, _sec(jx["solve_s"]), _sec(cb["solve_s"]), _ratio(ratio),
                     f"{jx['iterations']} / {cb['iterations']}", _num(rel, ".1e"),
                     _show_date(d["date"]), _machine(d), f"`{name}`"])
    head = ["problem", "images / points / obs", "jaxcal s", "Ceres s", "jaxcal / Ceres",
            "iterations (jaxcal / Ceres)", "cost vs Ceres (rel.)", "date", "machine", "results"]
    return _table(head, rows)


def _opencv_row(kind: str, d: dict) -> list:
    """(what, size, jaxcal s, OpenCV function, OpenCV s, ratio) of one OpenCV-peer result."""
    if kind == "calib":
        s = d["sizes"]
        return ["calibration (jaxcal adjuster vs cv2.calibrateCamera)",
                f"{s['n_img']} images, {s['n_obs']} corners", d["jaxcal"]["ba"]["wall_s"],
                d["cv2"]["wall_s"], d["ratio_ba_over_cv2"]]
    if kind == "rig":
        s = d["sizes"]
        return ["stereo rig (jaxcal, no covariance, vs cv2.stereoCalibrate)",
                f"{s['n_cam']} cameras x {s['n_frames']} frames, {s['n_obs']} corners",
                d["jaxcal"]["no_covariance"]["wall_s"], d["cv2"]["wall_s"], d["ratio_over_cv2"]]
    m = d["metrics"]
    n = d["num_points"]
    return [f"projection, {d['model']} (jaxcal vs cv2.projectPoints)", f"{n} points",
            n / m["jaxcal_points_per_s"]["value"], n / m["cv2_points_per_s"]["value"],
            m["time_ratio_jaxcal_over_cv2"]["value"]]


def opencv_rows(files: list[tuple[str, str, dict]]) -> list[str]:
    """Calibration, rig and projection results against OpenCV: the latest of each."""
    latest: dict = {}
    for kind, name, d in files:
        _latest(latest, kind, (_date(d["date"]), name), (name, d, _opencv_row(kind, d)))
    rows = []
    for kind in sorted(latest):
        name, d, (what, size, ours, peer, ratio) = latest[kind][1]
        rows.append([what, size, _sec(ours), _sec(peer), _ratio(ratio),
                     _show_date(d["date"]), _machine(d), f"`{name}`"])
    head = ["benchmark", "size", "jaxcal s", "OpenCV s", "jaxcal / OpenCV", "date", "machine",
            "results"]
    return _table(head, rows)


# ----------------------------------------------------------------------------- page


def covariance_rows(files: list[tuple[str, dict]]) -> list[str]:
    """One row per covariance_scale run: the selected inverse's time against the solve's."""
    rows = []
    for name, d in sorted(files, key=lambda f: _date(f[1].get("date"))):
        for r in d["rows"]:
            diff = r.get("max_rel_diff")
            rows.append([f"{r['n_img']} / {r['n_pt']} / {r['n_obs']}", str(r["n_c"]),
                         _sec(r["solve_s"]), _sec(r["covariance_s"]),
                         _sec(r["pose_sigmas_s"] + r["point_sigmas_s"]),
                         _ratio(r["covariance_over_solve"]),
                         _num(max(diff.values())) if diff else "-",
                         _show_date(d.get("date")), f"`{name}`"])
    head = ["images / points / obs", "n_c", "solve s", "covariance s", "pose + point sigmas s",
            "(covariance + sigmas) / solve", "max rel. diff. to dense", "date", "file"]
    return _table(head, rows) if rows else ["No results yet."]


def shapes_rows(files: list[tuple[str, dict]]) -> list[str]:
    """One row per uav_shapes shape, size and mode (fixed steps or to convergence): its
    latest run's auto choice against the fastest path."""
    latest = {}
    for name, d in sorted(files, key=lambda f: _date(f[1].get("date"))):
        mode = "to convergence" if d.get("converge") else f"{d.get('steps')} steps"
        for r in d["rows"]:
            latest[(r["shape"], r["n_img"], mode)] = (name, d, r)
    rows = []
    for (shape, n_img, mode), (name, d, r) in sorted(latest.items()):
        key = "solve_s" if d.get("converge") else "per_step_s"
        t = {p: v[key] for p, v in r["paths"].items() if key in v}
        ratio = r.get("auto_over_fastest")
        rows.append([shape, str(n_img), mode, r["auto"], r["fastest"],
                     _sec(t.get(r["auto"])), _sec(t.get(r["fastest"])),
                     _ratio(ratio) if ratio is not None else "stopped above the minimum",
                     "yes" if r["auto_within_tolerance"] else "**no**",
                     _show_date(d.get("date")), f"`{name}`"])
    head = ["shape", "images", "measured", "auto", "fastest", "auto s", "fastest s",
            "auto / fastest", f"within {files[0][1]['auto_tolerance'] if files else '-'}x",
            "date", "file"]
    return _table(head, rows) if rows else ["No results yet."]


def profile_rows(files: list[tuple[str, dict]]) -> list[str]:
    """One row per step_profile grid: ms per call of the phases that matter."""
    rows = []
    for name, d in sorted(files, key=lambda f: _date(f[1].get("date"))):
        for r in d["rows"]:
            ph = r["phases"]
            ms = {k: ph[k]["ms_per_call"] if k in ph else None
                  for k in ("descend", "linearize", "eliminate", "evaluate")}
            h = r.get("host_sparse_solve")
            rows.append([f"{r['n_img']} / {r['n_obs']}", r["linear_solver"],
                         *(_num(v, ".4g") if v is not None else "-" for v in ms.values()),
                         _num(h["ms_per_call"], ".4g") if h else "-",
                         _num(h["gflop_per_s"]) if h else "-",
                         _show_date(d.get("date")), f"`{name}`"])
    head = ["images / obs", "path", "descend ms", "linearize ms", "eliminate ms",
            "evaluate ms", "host factor + solve ms (in descend)", "factor GFLOP/s", "date",
            "file"]
    return _table(head, rows) if rows else ["No results yet."]


def classify(results: Path) -> dict[str, list]:
    """Sort every results JSON by its layout."""
    groups: dict[str, list] = {"bal": [], "colmap": [], "real_block": [], "opencv": [],
                               "covariance": [], "profile": [], "shapes": [], "other": [],
                               "unknown": []}
    for path in sorted(results.glob("*.json")):
        name = path.name
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            groups["unknown"].append((name, f"not readable as JSON ({type(e).__name__})"))
            continue
        if not isinstance(d, dict):
            groups["unknown"].append((name, "not a JSON object"))
            continue
        # a "rows" file names its benchmark under "meta" (bal) or at the top (the others)
        kind = (d.get("meta") or {}).get("benchmark") or d.get("benchmark")
        if kind == "bal":
            groups["bal"].append((name, d))
        elif kind == "colmap" and "results" in d:
            groups["colmap"].append((name, d))
        elif "colmap_ba" in d and "jaxcal_same_settings" in d:
            groups["real_block"].append((name, d))
        elif kind in ("calib", "rig", "projection") and "date" in d:
            groups["opencv"].append((kind, name, d))
        elif kind == "step_profile":
            groups["profile"].append((name, d))
        elif kind == "uav_shapes":
            groups["shapes"].append((name, d))
        elif kind == "covariance_scale":
            groups["covariance"].append((name, d))
        elif kind in UNTABULATED or name.startswith("compile-memory"):
            kind = kind or "compile_memory"
            groups["other"].append((name, d.get("date", "-"), UNTABULATED[kind]))
        else:
            groups["unknown"].append((name, "unknown layout"))
    return groups


def render(results: Path = RESULTS) -> str:
    g = classify(results)
    lines = [
        "# Benchmarks",
        "",
        "<!-- generated by `python -m benchmarks.make_docs` from benchmarks/results/*.json;"
        " edit the results or the script, not this page -->",
        "",
        "The latest result per problem and solver, from the JSON files in `benchmarks/results/`.",
        "Ratios are taken within one run: the solvers of a row ran in the same invocation, on",
        "the machine named beside it. Solve times exclude compilation and are the fastest of",
        "the run's repeats. `python -m benchmarks` makes new results (see its `--help`);",
        "`python -m benchmarks.make_docs` regenerates this page.",
        "",
        "## BAL problems: jaxcal, Ceres and scipy",
        "",
        "`python -m benchmarks --only bal` reads Ladybug-49 from `../shared/data/bal` and",
        "generates the synthetic problems. Each solver runs in its own process (peak RSS is",
        "that process's): Ceres through pycolmap's bundle adjuster (SPARSE_SCHUR, a C++ cost",
        "identical to the BAL/Snavely cost) and scipy's `least_squares` (trf with the",
        "Jacobian's sparsity). All minimise the same cost with a trivial loss to a relative cost",
        "decrease of 1e-6 in at most 100 iterations. The Ladybug points that lie behind every",
        "camera observing them are dropped for every solver (`read_bal(points_behind=\"drop\")`),",
        "since Ceres through pycolmap zeroes such residuals. The ratios compare with the Ceres",
        "run of the same invocation.",
        "",
        *bal_rows(g["bal"]),
        "",
        "## COLMAP models: jaxcal against COLMAP's bundle adjuster",
        "",
        "`jaxcal colmap-check` settings: the same model, datum and parameters refined by both.",
        "",
        *colmap_rows(g["colmap"], g["real_block"]),
        "",
        "## Calibration and projection: jaxcal against OpenCV",
        "",
        *opencv_rows(g["opencv"]),
        "",
        "## Posterior covariance for every camera and point",
        "",
        "`python -m benchmarks.covariance_scale`: a nadir UAV grid solved with the sparse",
        "Cholesky path, its covariance by the selected inverse (S^-1 on the sparse factor's",
        "pattern), and every image's and point's sigmas from it; with `--dense-check` also",
        "against the dense inverse of the same solution. jaxcal only.",
        "",
        *covariance_rows(g["covariance"]),
        "",
        "## Where an LM step's time goes",
        "",
        "`python -m benchmarks.step_profile`: the stepped solve's phases, each waited for and",
        "timed, per call (one call per LM step), on nadir UAV grids. jaxcal only.",
        "",
        *profile_rows(g["profile"]),
        "",
        "## Which linear solver `auto` picks, by block shape",
        "",
        "`python -m benchmarks.uav_shapes`: generated nadir blocks of other shapes than",
        "`benchmarks/uav_grid.py`'s (`uav_grid.SHAPES`: square and rectangular blocks, square",
        "footprints, overlaps, a corridor of two strips, a double grid, a grid with cross",
        "strips), each solved by every linear-solver path. The same shapes at full size run",
        "against Ceres in the BAL table above as `uav-<shape>`. \"N steps\": the time per LM",
        "step over N steps without early stopping; \"to convergence\": the solve time to the",
        "default tolerances, the fastest among the paths that reached the lowest final cost",
        "(pcg's inexact steps are cheaper per step but gain less). \"auto\" is what the plan",
        "chose in that run, with the cost constants of the code that ran it. jaxcal only;",
        "seconds exclude compilation.",
        "",
        *shapes_rows(g["shapes"]),
        "",
        "## Other recorded results",
        "",
        "These results measure jaxcal against itself or against accuracy targets, not against",
        "a peer's time; their numbers are in the JSON files.",
        "",
    ]
    lines += [f"- `{n}` ({_show_date(date)}): {what}" for n, date, what in g["other"]]
    if g["unknown"]:
        lines += ["", "Skipped (layout this script does not know):", ""]
        lines += [f"- `{n}`: {why}" for n, why in g["unknown"]]
    return "\n".join(lines) + "\n"


def cli(argv=None) -> int:
    # not `main`: `python -m benchmarks` runs every module of this package that has a main(),
    # passing the benchmarks' own arguments; this one writes documentation, not results
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--out", type=Path, default=PAGE)
    ap.add_argument("--check", action="store_true",
                    help="compare with the page on disk instead of writing it")
    args = ap.parse_args(argv)
    text = render(args.results)
    if args.check:
        same = args.out.is_file() and args.out.read_text() == text
        print(f"{args.out}: {'up to date' if same else 'stale: run python -m benchmarks.make_docs'}")
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(cli())
