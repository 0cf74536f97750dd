"""Scenario sets from TOML files (`jaxcal simulate --config scenario.toml`).

Format (see examples/scenario.toml for a commented example):

    title = "..."                 # optional
    [defaults]                    # merged into every scenario and dome-law entry
    trials = 4                    # any Scenario field (calibration, refine, dk1, ...)
    [defaults.block]              # BlockDesign fields
    [defaults.block.terrain]      # Terrain fields
    [defaults.block.camera]       # CameraSpec fields
    [defaults.noise]              # NoiseSpec fields; position_sigma_m = "none" | "rtk" | "gnss" | m
    [session]                     # CheckerboardSession fields (pre-calibration)
    [[scenario]]                  # one table per scenario: name (required) + overrides
    [[dome_law]]                  # dk1_fixed scenarios: name, dk1 + overrides

Unknown keys raise ValueError naming the file, the table and the valid keys.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import tomllib
from pathlib import Path

from .block import BlockDesign, CameraSpec, NoiseSpec
from .control import GNSS_SIGMA_M, RTK_SIGMA_M
from .dome import Scenario, Suite
from .precal import CheckerboardSession
from .terrain import Terrain

_TOP = ("title", "description", "defaults", "session", "scenario", "dome_law")


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _build(cls, table: dict, where: str):
    allowed = _fields(cls)
    bad = sorted(set(table) - allowed)
    if bad:
        raise ValueError(f"{where}: unknown key(s) {bad}; valid keys are {sorted(allowed)}.")
    try:
        return cls(**table)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from None


def _position_sigma(v, where):
    if v is None or (isinstance(v, str) and v.lower() == "none"):
        return None
    if isinstance(v, str):
        named = {"rtk": RTK_SIGMA_M, "gnss": GNSS_SIGMA_M}
        if v.lower() not in named:
            raise ValueError(f"{where}.position_sigma_m = {v!r}: use a number (m), 'none', 'rtk' or 'gnss'.")
        return named[v.lower()]
    return float(v)


def _check_noise(noise: dict, where: str) -> None:
    """Sigmas and outlier settings are non-negative numbers (else numpy says only "scale < 0")."""
    for key in ("sigma_px", "outlier_fraction", "outlier_px", "gcp_sigma_m", "position_sigma_m"):
        v = noise.get(key)
        if v is None or isinstance(v, str):
            continue
        vals = v if isinstance(v, tuple | list) else (v,)
        if not all(isinstance(x, int | float) and not isinstance(x, bool) and x >= 0 and x == x for x in vals):
            raise ValueError(f"{where}.{key} = {v!r}: must be a number >= 0.")
    f = noise.get("outlier_fraction")
    if isinstance(f, int | float) and f > 1:
        raise ValueError(f"{where}.outlier_fraction = {f!r}: must be between 0 and 1.")


def scenario_from_table(t: dict, where: str) -> Scenario:
    t = copy.deepcopy(t)
    block = t.pop("block", {})
    noise = t.pop("noise", {})
    terrain = block.pop("terrain", {})
    camera = block.pop("camera", {})
    if "gcp_sigma_m" in noise:
        noise["gcp_sigma_m"] = tuple(noise["gcp_sigma_m"])
    _check_noise(noise, f"{where}: noise")
    if "position_sigma_m" in noise:
        noise["position_sigma_m"] = _position_sigma(noise["position_sigma_m"], f"{where}.noise")
    design = _build(BlockDesign, {**block, "terrain": _build(Terrain, terrain, f"{where}.block.terrain"),
                                  "camera": _build(CameraSpec, camera, f"{where}.block.camera")},
                    f"{where}.block")
    if "name" not in t:
        raise ValueError(f"{where}: every scenario needs a name = \"...\".")
    if "refine" in t:
        t["refine"] = tuple(t["refine"])
    return _build(Scenario, {**t, "design": design, "noise": _build(NoiseSpec, noise, f"{where}.noise")}, where)


def load_suite(path: str | os.PathLike) -> Suite:
    """A `Suite` from a TOML scenario file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"scenario file {path} does not exist.") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    bad = sorted(set(data) - set(_TOP))
    if bad:
        raise ValueError(f"{path}: unknown top-level key(s) {bad}; valid are {list(_TOP)}.")
    defaults = data.get("defaults", {})
    scen = data.get("scenario", [])
    law = data.get("dome_law", [])
    if not scen and not law:
        raise ValueError(f"{path}: no [[scenario]] or [[dome_law]] tables; nothing to simulate.")
    scenarios = tuple(scenario_from_table(_merge(defaults, s), f"{path}: scenario[{i}]")
                      for i, s in enumerate(scen))
    dome = []
    for i, s in enumerate(law):
        t = _merge(defaults, s)
        t["calibration"] = "dk1_fixed"
        t.setdefault("trials", 1)
        if "dk1" not in t:
            raise ValueError(f"{path}: dome_law[{i}] needs dk1 = <k1 error>.")
        dome.append(scenario_from_table(t, f"{path}: dome_law[{i}]"))
    names = [s.name for s in scenarios + tuple(dome)]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{path}: scenario names must be unique; repeated: {dup}.")
    session = _build(CheckerboardSession, data.get("session", {}), f"{path}: [session]")
    return Suite(title=data.get("title", path.stem), scenarios=scenarios, dome_law=tuple(dome),
                 session=session, description=data.get("description", ""))


# ----------------------------------------------------------------------------- writing


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v or v in (float("inf"), float("-inf")):
            raise ValueError(f"cannot write {v} to a scenario file.")
        return repr(v)
    if isinstance(v, str):
        import json

        return json.dumps(v)  # a TOML basic string for these names and descriptions
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to a scenario file.")


def _table_lines(obj) -> list[str]:
    out = []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) or v is None:
            continue
        out.append(f"{f.name} = {_toml_value(v)}")
    return out


def scenario_toml(sc: Scenario, *, title: str, description: str = "", comment: str = "") -> str:
    """A scenario file (one [[scenario]], every field written out) that `load_suite` reads back
    into an equal `Scenario` (tests/sim/test_config_write.py; dk1_fixed scenarios come back as
    [[scenario]] entries, not [[dome_law]])."""
    lines = [f"# {ln}" if ln else "#" for ln in comment.splitlines()]
    lines += [f"title = {_toml_value(title)}"]
    if description:
        lines.append(f"description = {_toml_value(description)}")
    lines += ["", "[[scenario]]"]
    lines += _table_lines(sc)  # refine = None (the model's default set) is left out
    d = sc.design
    lines += ["", "[scenario.block]"] + _table_lines(d)
    lines += ["", "[scenario.block.terrain]"] + _table_lines(d.terrain)
    lines += ["", "[scenario.block.camera]"] + _table_lines(d.camera)
    lines += ["", "[scenario.noise]"] + _table_lines(sc.noise)
    if sc.noise.position_sigma_m is None:
        lines.append('position_sigma_m = "none"')
    return "\n".join(lines) + "\n"
