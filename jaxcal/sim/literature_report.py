"""literature.json, report.md and PNGs of `jaxcal literature` (see jaxcal/sim/literature.py).

Every finding gets the same layout whatever its status: the claim, the simulated numbers
(expected = posterior sigma of the first trial, realised = Monte Carlo RMSE), the checks with
their computed sentences, and the sweep that locates where a failed check holds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._json import to_json
from .literature import pooled, trial_values


def _public(entry: dict) -> dict:
    return {k: v for k, v in entry.items() if not k.startswith("_")}


def literature_json(run: dict) -> dict:
    """The Contract document: {findings: [{id, source, claim, status, metrics, scenario_file,
    ...}], counts, wall_s}."""
    fs = [_public(e) for e in run["findings"]]
    counts = {s: sum(f["status"] == s for f in fs) for s in ("reproduced", "partly", "not")}
    return to_json({"findings": fs, "counts": counts, "wall_s": run["wall_s"]})


def _bars(entry: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = entry["_results"]
    names = list(res)
    z = [1000 * pooled(res[n]) for n in names]
    se = []
    for n in names:
        v = trial_values(res[n]) ** 2
        se.append(1000 * (np.sqrt(v.mean() + v.std(ddof=1) / np.sqrt(len(v))) - np.sqrt(v.mean()))
                  if len(v) > 1 else 0.0)
    sig = [1000 * res[n].metrics["z_sigma_posterior_m"] if res[n].metrics.get("z_sigma_posterior_m")
           else np.nan for n in names]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.8 * len(names) + 2), 3.6))
    x = np.arange(len(names))
    ax.bar(x, z, yerr=se, capsize=3, color="tab:blue", label="realised Z RMSE (Monte Carlo, ±1 SE)")
    ax.plot(x, sig, "kD", ms=5, label="expected (posterior Z sigma)")
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("check-point Z error (mm)")
    ax.set_yscale("log")
    ax.set_title(f"{entry['source']}: {entry['status']}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _law(entry: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    law = entry["_law"]
    p = np.array([1000 * e["predicted_m"] for e in law])
    m = np.array([1000 * e["measured_m"] for e in law])
    fig, ax = plt.subplots(figsize=(4.4, 4.0))
    lim = 1.15 * max(np.max(np.abs(p)), np.max(np.abs(m)))
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="dk1 D² / (4H)")
    ax.fill_between([-lim, lim], [-0.8 * lim, 0.8 * lim], [-1.25 * lim, 1.25 * lim], color="0.9",
                    label="0.8-1.25 x")
    ax.plot(p, m, "o", color="tab:red", label="simulated")
    for e, pi, mi in zip(law, p, m, strict=True):
        ax.annotate(e["name"], (pi, mi), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("predicted centre-to-edge dome (mm)")
    ax.set_ylabel("fitted dome amplitude (mm)")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _locate(entry: dict, loc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v = [r["value"] for r in loc["rows"]]
    fig, ax = plt.subplots(figsize=(4.8, 3.4))
    ax.plot(v, [1000 * r["z_rmse_m"] for r in loc["rows"]], "o-", label="varied scenario")
    ax.plot(v, [1000 * r["z_rmse_against_m"] for r in loc["rows"]], "s--", label=loc["against"])
    ax.set_xlabel(loc["field"])
    ax.set_ylabel("check-point Z RMSE (mm)")
    ax.set_title(loc["question"], fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ranking(entry: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = entry["_results"]
    order = sorted(res, key=lambda n: pooled(res[n]))
    fig, ax = plt.subplots(figsize=(5.6, 0.3 * len(order) + 1.2))
    ax.barh(range(len(order)), [1000 * pooled(res[n]) for n in order], color="tab:green")
    ax.set_yticks(range(len(order)), order, fontsize=7)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("check-point Z RMSE (mm, log scale)")
    ax.set_title("configurations ranked (best first)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(out: Path, run: dict) -> dict:
    """PNGs per finding; returns {finding id: [file names]}."""
    files = {}
    for e in run["findings"]:
        names = []
        if e["_results"]:
            _bars(e, out / f"{e['id']}.png")
            names.append(f"{e['id']}.png")
        if e["_law"]:
            _law(e, out / f"{e['id']}_law.png")
            names.append(f"{e['id']}_law.png")
        if len(e["_results"]) >= 8:
            _ranking(e, out / f"{e['id']}_ranking.png")
            names.append(f"{e['id']}_ranking.png")
        for i, loc in enumerate(e["locate"]):
            _locate(e, loc, out / f"{e['id']}_locate{i + 1}.png")
            names.append(f"{e['id']}_locate{i + 1}.png")
        files[e["id"]] = names
    return files


def markdown(run: dict, files: dict) -> str:
    fs = run["findings"]
    counts = {s: sum(f["status"] == s for f in fs) for s in ("reproduced", "partly", "not")}
    lines = ["# The simulator against the literature", "",
             f"{len(fs)} findings: {counts['reproduced']} reproduced, {counts['partly']} partly, "
             f"{counts['not']} not ({run['wall_s']:.0f} s). Each scenario file states its set-up "
             "assumptions; none was tuned to agree. 'Significant' means more than 2 standard errors "
             "of the Monte Carlo trials.", "",
             "| finding | source | status | checks passed |", "|---|---|---|---|"]
    for f in fs:
        n = sum(c["passed"] for c in f["checks"])
        lines.append(f"| {f['id']} | {f['source']} | **{f['status']}** | {n} of {len(f['checks'])} |")
    for f in fs:
        lines += ["", f"## {f['id']}: {f['status']}", "", f"*{f['source']}.* Claim: {f['claim']}", "",
                  f"Scenario file: `{Path(f['scenario_file']).name}`.", ""]
        res = f["_results"]
        if res:
            lines += ["| scenario | trials | Z RMSE (mm) | posterior Z sigma (mm) | dome (mm) |",
                      "|---|---|---|---|---|"]
            for name, r in res.items():
                m = r.metrics
                sig = m.get("z_sigma_posterior_m")
                se = m.get("dome_amplitude_se_m")
                dome = f"{1000 * m['dome_amplitude_m']:+.1f}" + ("" if se is None else f" ± {1000 * se:.1f}")
                lines.append(f"| {name} | {len(r.trial_metrics)} | {1000 * pooled(r):.1f} | "
                             f"{'-' if sig is None else f'{1000 * sig:.1f}'} | {dome} ({m['dome_shape']}) |")
            lines.append("")
        for c in f["checks"]:
            lines.append(f"- {'✔' if c['passed'] else '✘'} {c['text']}")
        for loc in f["locate"]:
            lines += ["", f"**Where does it hold?** {loc['text']}"]
        for w in f.get("warnings", []):
            lines += [f"- warning: {w}"]
        for p in files.get(f["id"], []):
            lines += ["", f"![{p}]({p})"]
    return "\n".join(lines) + "\n"


def write_report(out: str | Path, run: dict) -> dict:
    """literature.json, report.md and PNGs into `out` (an existing folder)."""
    from .._fileio import atomic_write_text

    out = Path(out)
    files = write_plots(out, run)
    doc = literature_json(run)
    atomic_write_text(out / "literature.json", json.dumps(doc, indent=2))
    atomic_write_text(out / "report.md", markdown(run, files))
    return doc
