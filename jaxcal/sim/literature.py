"""The simulator against the literature: published dome-effect and calibration findings, each a
scenario file (examples/literature/) and a test of its claim on the simulated numbers.

A finding is reproduced when every one of its checks holds, "partly" when some do, "not" when
none does. A check compares Monte Carlo results with their uncertainty: Z RMSE of scenario A is
"lower" than B's only when the log ratio of their pooled RMSEs exceeds 2 standard errors
(delta method on the per-trial mean squared errors); "differ little" means the ratio lies within
a stated band *and* says whether the difference is significant. Every sentence of the report is
made from the numbers beside it. Where a claim fails, a `Locate` sweep varies one setting of a
scenario to find where the claim does hold (e.g. the height separation at which two flying
heights stop beating a 5 deg tilt), and the report says what it found, including nothing.

Nothing here is tuned until it agrees: the scenario files state their assumptions and were
fixed before the first run.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

STATUSES = ("reproduced", "partly", "not")


# ----------------------------------------------------------------------------- statistics


def trial_values(res, key: str = "z_rmse_m") -> np.ndarray:
    """Per-trial values of a metric of a ScenarioResult (trial 0 alone when trials = 1)."""
    return np.array([float(t[key]) for t in res.trial_metrics], float)


def rmse_ratio(a, b, key: str = "z_rmse_m") -> dict:
    """Pooled RMSE of `a` over `b` (ScenarioResults), with the standard error of log(ratio)
    from the per-trial mean squared errors (delta method) and |log ratio| > 2 SE as
    "significant". se/significant are None when either side has a single trial."""
    ma, mb = trial_values(a, key) ** 2, trial_values(b, key) ** 2
    ratio = float(np.sqrt(ma.mean() / mb.mean())) if mb.mean() > 0 else float("inf")
    if len(ma) < 2 or len(mb) < 2 or ma.mean() <= 0 or mb.mean() <= 0:
        return {"ratio": ratio, "se_log": None, "significant": None}
    ra = ma.std(ddof=1) / np.sqrt(len(ma)) / ma.mean()
    rb = mb.std(ddof=1) / np.sqrt(len(mb)) / mb.mean()
    se = float(0.5 * np.hypot(ra, rb))
    return {"ratio": ratio, "se_log": se, "significant": bool(abs(np.log(ratio)) > 2 * se)}


def pooled(res, key: str = "z_rmse_m") -> float:
    return float(np.sqrt(np.mean(trial_values(res, key) ** 2)))


def random_part(res) -> float:
    """RMS over trials of the check-point Z spread about the block mean (m): sqrt(rmse^2 - mean^2)."""
    r, m = trial_values(res, "z_rmse_m"), trial_values(res, "z_mean_m")
    return float(np.sqrt(np.mean(np.maximum(r**2 - m**2, 0.0))))


def _mm(v: float) -> str:
    return f"{1000 * v:.1f} mm"


@dataclasses.dataclass
class Check:
    """One testable part of a claim: passed or not, and the sentence that says so."""

    name: str
    passed: bool
    text: str


UNIDENTIFIED = 5.0  # posterior Z sigma over realised Z RMSE above which the data do not fix Z


def identified(res) -> bool:
    """Whether the block's heights are fixed by its data: the posterior check-point Z sigma is
    not more than UNIDENTIFIED times the realised Z RMSE. Where it is (no GCP, nadir over flat
    ground: f and the heights trade one for the other), the solve stays near its start values
    and the realised error says how good the start was, not the block."""
    s = res.metrics.get("z_sigma_posterior_m")
    return s is None or not s > UNIDENTIFIED * pooled(res)


def accuracy(res) -> float:
    """The Z accuracy a check compares: the realised Monte Carlo RMSE where the block
    determines its heights, else the expected (posterior) Z sigma."""
    return pooled(res) if identified(res) else float(res.metrics["z_sigma_posterior_m"])


def _acc_text(res, name) -> str:
    if identified(res):
        return f"{_mm(pooled(res))} ({name})"
    return (f"{_mm(accuracy(res))} ({name}, expected: its heights are not determined by the data, "
            f"posterior Z sigma {_mm(accuracy(res))} against a realised {_mm(pooled(res))} that "
            "reflects the start values)")


def lower(results: dict, a: str, b: str, what: str, factor: float = 1.0) -> Check:
    """Check that scenario a's Z accuracy is significantly below b's (by `factor` at least):
    realised RMSEs with their Monte Carlo error where both blocks determine their heights;
    otherwise expected accuracies (`accuracy`), "significant" meaning a factor of 2 apart."""
    ra, rb = results[a], results[b]
    need = f" (needed: {factor:g}x lower)" if factor > 1 else ""
    if identified(ra) and identified(rb):
        c = rmse_ratio(ra, rb)
        ok = bool(c["significant"]) and c["ratio"] < 1.0 / factor
        se = "" if c["se_log"] is None else f", log-ratio SE {c['se_log']:.2f}"
        sig = (("significantly" if c["significant"] else "not significantly") if c["se_log"] is not None
               else "(one trial)")
        direction = "lower" if c["ratio"] < 1 else "higher"
        return Check(f"{a} < {b}", ok,
                     f"{what}: Z RMSE {_mm(pooled(ra))} ({a}) vs {_mm(pooled(rb))} ({b}), "
                     f"ratio {c['ratio']:.2f}, {sig} {direction}{se}{need}.")
    ratio = accuracy(ra) / accuracy(rb)
    ok = ratio < min(0.5, 1.0 / factor)
    return Check(f"{a} < {b}", ok,
                 f"{what}: Z accuracy {_acc_text(ra, a)} vs {_acc_text(rb, b)}, ratio {ratio:.2f} "
                 f"({'lower' if ratio < 1 else 'higher'}; compared as expected values, a factor of 2 "
                 f"counts){need}.")


# ----------------------------------------------------------------------------- findings


@dataclasses.dataclass(frozen=True)
class Locate:
    """A sweep run when check `check` fails: scenario `base` with `field` (dotted: `block.x`,
    `noise.x` or a Scenario field) set to each of `values`, compared on Z RMSE with scenario
    `against` (as run, or with the same value when `vary_against`)."""

    check: str
    base: str
    field: str
    values: tuple
    against: str
    question: str
    holds_when: str = "above"  # the claim holds where base's Z RMSE is above / below against's
    vary_against: bool = False  # set the field in `against` too (a like-for-like comparison)


@dataclasses.dataclass(frozen=True)
class Finding:
    id: str
    source: str
    claim: str
    scenario_file: str
    evaluate: Callable  # (results by name, dome-law entries) -> (checks, metrics)
    locate: tuple[Locate, ...] = ()


def _f1(r, law):
    checks = [lower(r, "tilt_5deg", "nadir", "a 5 deg forward tilt mitigates the dome"),
              lower(r, "two_patterns", "nadir", "two patterns at 90 deg mitigate it"),
              lower(r, "two_heights", "nadir", "vertically separated lines help")]
    c = rmse_ratio(r["two_heights"], r["tilt_5deg"])
    ok = c["ratio"] > 1.0 and bool(c["significant"])
    checks.append(Check("two_heights > tilt_5deg", ok,
                        f"... but less than the tilt: Z RMSE two heights {_mm(pooled(r['two_heights']))} vs "
                        f"tilt {_mm(pooled(r['tilt_5deg']))} (ratio {c['ratio']:.2f}, "
                        f"{'significant' if c['significant'] else 'not significant'}); the claim needs "
                        "the two heights to be significantly worse."))
    return checks, {f"z_rmse_{k}_m": pooled(v) for k, v in r.items()} | {
        f"dome_{k}_m": float(v.metrics["dome_amplitude_m"]) for k, v in r.items()}


def _f2(r, law):
    c = rmse_ratio(r["with_decentring"], r["radial_only"])
    checks = [Check("with_decentring > radial_only", c["ratio"] > 1 and bool(c["significant"]),
                    f"freeing p1, p2 under a 5 deg tilt: Z RMSE {_mm(pooled(r['with_decentring']))} vs "
                    f"{_mm(pooled(r['radial_only']))} held (ratio {c['ratio']:.2f}, "
                    f"{'significant' if c['significant'] else 'not significant'}).")]
    corr = r["with_decentring"].metrics.get("corr_cx_p1")
    m = {"z_rmse_radial_only_m": pooled(r["radial_only"]),
         "z_rmse_with_decentring_m": pooled(r["with_decentring"]), "ratio": c["ratio"],
         "corr_cx_p1": None if corr is None else float(corr)}
    return checks, m


_F3_CONTROLS = ("gcp4", "gcp9", "rtk")


def _f3(r, law):
    checks = []
    # (a) obliques are the key requirement in flat terrain: >= 2x lower Z RMSE for each control
    for ctl in _F3_CONTROLS:
        checks.append(lower(r, f"flat_oblique_{ctl}", f"flat_nadir_{ctl}",
                            f"flat terrain, control {ctl}: obliques", factor=2.0))
    # (b) ground-control density is not: going 4 -> 9 GCPs changes Z RMSE less than obliques do
    dens = accuracy(r["flat_nadir_gcp9"]) / accuracy(r["flat_nadir_gcp4"])
    obl = accuracy(r["flat_oblique_gcp4"]) / accuracy(r["flat_nadir_gcp4"])
    checks.append(Check("density < obliques", abs(np.log(dens)) < abs(np.log(obl)),
                        f"flat nadir: 4 -> 9 GCPs changes Z RMSE by a factor {dens:.2f}, adding "
                        f"obliques by {obl:.2f}: density matters "
                        f"{'less' if abs(np.log(dens)) < abs(np.log(obl)) else 'more'} than obliques."))
    # (c) aerial control (RTK positions) overall more accurate than GCPs: geometric mean over
    # terrain x strips, against both GCP layouts
    cells = [f"{t}_{s}" for t in ("flat", "hilly") for s in ("nadir", "oblique")]
    gm = {ctl: float(np.exp(np.mean([np.log(accuracy(r[f"{c}_{ctl}"])) for c in cells])))
          for ctl in _F3_CONTROLS}
    wins = sum(accuracy(r[f"{c}_rtk"]) < min(accuracy(r[f"{c}_gcp4"]), accuracy(r[f"{c}_gcp9"]))
               for c in cells)
    checks.append(Check("rtk < gcp overall", gm["rtk"] < min(gm["gcp4"], gm["gcp9"]),
                        f"geometric-mean Z accuracy over terrain x strips: RTK {_mm(gm['rtk'])}, 4 GCPs "
                        f"{_mm(gm['gcp4'])}, 9 GCPs {_mm(gm['gcp9'])}; RTK best in {wins} of {len(cells)} cells."))
    z = {k: accuracy(v) for k, v in r.items()}
    unident = sorted(k for k, v in r.items() if not identified(v))
    zi = {k: v for k, v in z.items() if k not in unident}  # the gap among determined blocks
    spread = max(zi.values()) / min(zi.values())
    checks.append(Check("gap ~ order of magnitude", spread >= 5.0,
                        f"best to worst configuration whose heights the data determine: "
                        f"{_mm(min(zi.values()))} ({min(zi, key=zi.get)}) to {_mm(max(zi.values()))} "
                        f"({max(zi, key=zi.get)}), a factor {spread:.1f} (the claim: approaching 10; "
                        "checked as >= 5)"
                        + (f"; {unident} do not determine their heights at all (expected Z sigma "
                           f"{', '.join(_mm(z[k]) for k in unident)})." if unident else ".")))
    m = {f"z_rmse_{k}_m": pooled(v) for k, v in r.items()} | {
        f"z_accuracy_{k}_m": v for k, v in z.items()} | {
        "geomean_rtk_m": gm["rtk"], "geomean_gcp4_m": gm["gcp4"], "geomean_gcp9_m": gm["gcp9"],
        "best_to_worst": spread}
    return checks, m


def _f4(r, law):
    checks = [lower(r, "rtk_tilt_10deg", "rtk_nadir", "RTK with a tilted camera against RTK nadir",
                    factor=3.0)]
    d = r["rtk_tilt_10deg"].metrics
    da, dn = abs(float(d["dome_amplitude_m"])), abs(float(r["rtk_nadir"].metrics["dome_amplitude_m"]))
    nearly = (not d.get("dome_significant")) or da < dn / 3
    checks.append(Check("rtk tilt dome ~ 0", bool(nearly),
                        f"dome with RTK + tilt {_mm(da)} ({d['dome_shape']}) vs RTK nadir {_mm(dn)}: "
                        f"{'almost removed' if nearly else 'not removed'} (needed: not significant or "
                        "below a third)."))
    checks.append(lower(r, "gnss_centre_gcp", "gnss_no_gcp", "one centre GCP without RTK", factor=2.0))
    m = {f"z_rmse_{k}_m": pooled(v) for k, v in r.items()} | {
        f"dome_{k}_m": float(v.metrics["dome_amplitude_m"]) for k, v in r.items()}
    return checks, m


def _f5(r, law):
    checks, m = [], {}
    for name, res in sorted(r.items(), key=lambda kv: kv[1].scenario.design.height_m):
        H = res.scenario.design.height_m
        rp = random_part(res)
        pct = 100 * rp / H
        m[f"random_z_{name}_percent_of_height"] = pct
        m[f"z_rmse_{name}_m"] = pooled(res)
        note = ("" if identified(res) else
                f" Its heights are not determined by the data (posterior Z sigma "
                f"{_mm(res.metrics['z_sigma_posterior_m'])}): the realised error reflects the start "
                "values, so this check cannot confirm the claim.")
        checks.append(Check(f"{name} ~ 0.1 % H", identified(res) and 0.05 <= pct <= 0.2,
                            f"H = {H:g} m: random Z error {_mm(rp)} = {pct:.3f} % of H (Z RMSE with the "
                            f"datum shift {_mm(pooled(res))}); 'about 0.1 %' checked as 0.05-0.2 %."
                            + note))
    return checks, m


def _f6(r, law):
    c = rmse_ratio(r["strong_precal"], r["strong_self"])
    little = 0.8 <= c["ratio"] <= 1.25
    checks = [Check("strong: differ little", little,
                    f"strong geometry: pre-calibration {_mm(pooled(r['strong_precal']))} vs "
                    f"self-calibration {_mm(pooled(r['strong_self']))} (ratio {c['ratio']:.2f}, "
                    f"{'significant' if c['significant'] else 'not significant'}; 'little' = within "
                    "0.8-1.25).")]
    checks.append(lower(r, "weak_precal", "weak_self", "weak geometry: a pre-calibration held fixed"))
    d = rmse_ratio(r["weak_precal_drift"], r["weak_self"])
    checks.append(Check("drifted precal loses", d["ratio"] >= 1.0 or not d["significant"],
                        f"weak geometry, pre-calibration with f off by 0.5 %: Z RMSE "
                        f"{_mm(pooled(r['weak_precal_drift']))} vs self-calibration "
                        f"{_mm(pooled(r['weak_self']))} (ratio {d['ratio']:.2f}): "
                        f"{'its advantage is gone' if d['ratio'] >= 1.0 or not d['significant'] else 'it still wins'}."))
    m = {f"z_rmse_{k}_m": pooled(v) for k, v in r.items()}
    return checks, m


def _f7(r, law):
    checks, m = [], {}
    for e in law:
        ok = e["ratio"] is not None and 0.8 <= e["ratio"] <= 1.25
        D_H = e["width_m"] / e["height_m"]
        m[f"ratio_{e['name']}"] = e["ratio"]
        checks.append(Check(e["name"], bool(ok),
                            f"{e['name']} (D/H {D_H:.1f}, {e['geometry']}): dk1 {e['dk1']:+g} predicts "
                            f"{_mm(e['predicted_m'])}, measured {_mm(e['measured_m'])} "
                            f"(ratio {e['ratio']:.2f}; sign and size checked as 0.8-1.25)."))
    return checks, m


FINDINGS: tuple[Finding, ...] = (
    Finding("james_robson_2014", "James & Robson 2014, ESPL 39",
            "A ~5 deg forward tilt and two patterns at an angle mitigate the nadir self-calibration "
            "dome; vertically separated flight lines help, but less than the tilt.",
            "f1_james_robson_2014.toml", _f1,
            (Locate("two_heights > tilt_5deg", "two_heights", "block.second_height_m",
                    (105.0, 110.0, 120.0), "tilt_5deg",
                    "At which height separation do two heights stop beating a 5 deg tilt?"),)),
    Finding("james_2020_decentring", "James, Antoniazza, Robson & Lane 2020, ESPL 45",
            "With gentle off-nadir angles (< ~15 deg), freeing the decentring terms can degrade "
            "accuracy (radial-decentring correlation).",
            "f2_james_2020_decentring.toml", _f2,
            (Locate("with_decentring > radial_only", "with_decentring", "block.tilt_deg",
                    (0.0, 15.0), "radial_only",
                    "At which tilt does freeing p1, p2 degrade accuracy?", vary_against=True),)),
    Finding("roncella_forlani_2021", "Roncella & Forlani 2021, Sensors 21, 6090",
            "Oblique strips are the key requirement in flat terrain, ground-control density is not; "
            "accurate camera-station positions are overall more accurate than GCPs; the gap between "
            "configurations approaches an order of magnitude.",
            "f3_roncella_forlani_2021.toml", _f3),
    Finding("rtk_tilt_centre_gcp_2021", "RTK-UAV study 2021, J-STAGE JASS 37(2)",
            "RTK camera positions with a tilted camera almost remove doming; one GCP at the block "
            "centre improves non-RTK blocks a lot.",
            "f4_rtk_tilt_centre_gcp.toml", _f4),
    Finding("carbonneau_dietrich_2017", "Carbonneau & Dietrich 2017, ESPL 42",
            "Direct georeferencing of consumer UAV blocks: random errors about 0.1 % of the flying "
            "height.",
            "f5_direct_georeferencing.toml", _f5),
    Finding("harwin_2015", "Harwin, Lucieer & Wallace 2015, Remote Sensing 7, 11933",
            "With good geometry (nadir + oblique, dense GCPs) pre-calibration and on-the-job "
            "self-calibration differ little; with weak geometry a pre-calibration held fixed wins "
            "unless it has drifted.",
            "f6_harwin_2015_precal.toml", _f6,
            (Locate("drifted precal loses", "weak_precal_drift", "precal_focal_error",
                    (0.02, 0.05), "weak_self",
                    "How far must the pre-calibration's focal length drift before self-calibration "
                    "wins under weak control?"),)),
    Finding("dome_law", "Wackrow & Chandler 2011; James & Robson 2014",
            "A radial distortion error dk1 held fixed bends a nadir block by dk1 D^2 / (4 H), with "
            "that sign, over D/H and terrain relief.",
            "f7_dome_law.toml", _f7),
)


def scenarios_dir() -> Path:
    """examples/literature/ of the source tree this package runs from."""
    return Path(__file__).resolve().parents[2] / "examples" / "literature"


def select(only: str | None) -> tuple[Finding, ...]:
    """Findings named by a comma list of ids (or their 1-based numbers); all when None."""
    if not only:
        return FINDINGS
    ids = [s.strip() for s in only.split(",") if s.strip()]
    out = []
    for s in ids:
        if s.isdigit() and 1 <= int(s) <= len(FINDINGS):
            out.append(FINDINGS[int(s) - 1])
            continue
        hit = [f for f in FINDINGS if f.id == s]
        if not hit:
            raise ValueError(f"unknown finding {s!r}; valid: {', '.join(f.id for f in FINDINGS)} "
                             f"(or 1-{len(FINDINGS)}).")
        out.append(hit[0])
    return tuple(out)


# ----------------------------------------------------------------------------- running


def _set_field(sc, dotted: str, value):
    """A copy of Scenario `sc` with a dotted field (`block.x`, `noise.x`, or a Scenario field) set."""
    head, _, rest = dotted.partition(".")
    if head == "block":
        return sc.replace(design=dataclasses.replace(sc.design, **{rest: value}))
    if head == "noise":
        return sc.replace(noise=dataclasses.replace(sc.noise, **{rest: value}))
    return sc.replace(**{dotted: value})


def status_of(checks: list[Check]) -> str:
    n = sum(c.passed for c in checks)
    return "reproduced" if n == len(checks) else "partly" if n else "not"


def _run_locate(loc: Locate, suite, results, say, trials) -> dict:
    from . import dome

    precal = {}

    def run_scenario(sc, progress=None):
        if sc.calibration.startswith("precal"):  # the suite's lab session, as run_suite does
            key = (sc.design, sc.refine)
            if key not in precal:
                precal[key] = dome.precalibrate(sc.design, sc.refine, suite.session)
            return dome.run_scenario(sc, precal=precal[key], progress=progress)
        return dome.run_scenario(sc, progress=progress)

    def variant(name, v):
        sc = next(s for s in suite.scenarios if s.name == name)
        sc = sc if trials is None else sc.replace(trials=trials)
        return _set_field(sc, loc.field, v).replace(name=f"{name}@{loc.field}={v:g}")

    base0 = next(s for s in suite.scenarios if s.name == loc.base)
    runs = [(_get_field(base0, loc.field), results[loc.base], results[loc.against])]
    for v in loc.values:
        say(f"  locate: {loc.base} with {loc.field} = {v:g}")
        rb = run_scenario(variant(loc.base, v), progress=say)
        ra = run_scenario(variant(loc.against, v), progress=say) if loc.vary_against else results[loc.against]
        runs.append((float(v), rb, ra))
    runs.sort(key=lambda x: x[0])
    rows, holds, unclear = [], [], []
    for v, rb, ra in runs:
        c = rmse_ratio(rb, ra)
        right_way = c["ratio"] > 1 if loc.holds_when == "above" else c["ratio"] < 1
        (holds if right_way and c["significant"] else unclear if not c["significant"] else []).append(v)
        rows.append({"value": v, "z_rmse_m": pooled(rb), "z_rmse_against_m": pooled(ra),
                     "ratio": c["ratio"], "significant": c["significant"]})
    text = (f"{loc.question} Swept {loc.field} over {[r['value'] for r in rows]}: Z RMSE of {loc.base} "
            + ", ".join(f"{_mm(r['z_rmse_m'])} vs {_mm(r['z_rmse_against_m'])} at {r['value']:g}"
                        for r in rows)
            + f" ({loc.against}{' at the same value' if loc.vary_against else ' as run'}). "
            + (f"The claim holds significantly at {loc.field} = {holds}" if holds
               else "The claim holds significantly at none of these values")
            + (f"; the two are not distinguishable at {unclear}." if unclear else "."))
    return {"check": loc.check, "field": loc.field, "against": loc.against,
            "question": loc.question, "text": text, "holds_at": holds, "rows": rows}


def _get_field(sc, dotted):
    head, _, rest = dotted.partition(".")
    obj = sc.design if head == "block" else sc.noise if head == "noise" else sc
    v = getattr(obj, rest if head in ("block", "noise") else dotted)
    return float(v) if v is not None else float("nan")


def run_finding(f: Finding, *, directory: Path | None = None, trials: int | None = None,
                progress=None, locate: bool = True) -> dict:
    """Run one finding's scenario file and evaluate its claim; returns the finding's entry
    (JSON-able, with "_results" / "_law" for plots)."""
    from .config import load_suite
    from .dome import run_suite

    say = progress or (lambda msg: None)
    path = (directory or scenarios_dir()) / f.scenario_file
    suite = load_suite(path)
    t0 = time.perf_counter()
    out = run_suite(suite, progress=say, trials=trials)
    results = {r.metrics["name"]: r for r in out["results"]}
    law = out["report"]["dome_law"]
    checks, metrics = f.evaluate(results, law)
    located = []
    if locate:
        for loc in f.locate:
            failed = [c for c in checks if c.name == loc.check and not c.passed]
            if failed:
                say(f"{f.id}: '{loc.check}' does not hold; locating where it does")
                located.append(_run_locate(loc, suite, results, say, trials))
    status = status_of(checks)
    warnings = list(out["report"].get("warnings", []))
    return {"id": f.id, "source": f.source, "claim": f.claim, "status": status,
            "metrics": {k: (None if v is None else float(v)) for k, v in metrics.items()},
            "scenario_file": str(path), "checks": [dataclasses.asdict(c) for c in checks],
            "locate": located,
            "warnings": warnings, "wall_s": time.perf_counter() - t0,
            "trials": {k: len(v.trial_metrics) for k, v in results.items()},
            "_results": results, "_law": law}


def run_literature(findings=FINDINGS, *, directory=None, trials=None, progress=None) -> dict:
    """Every finding in turn; {"findings": [...], "wall_s"}."""
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    entries = []
    for i, f in enumerate(findings):
        say(f"finding {i + 1}/{len(findings)}: {f.id} ({f.source})")
        e = run_finding(f, directory=directory, trials=trials, progress=say)
        say(f"  -> {e['status']}")
        entries.append(e)
    return {"findings": entries, "wall_s": time.perf_counter() - t0}
