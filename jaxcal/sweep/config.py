"""Sweep files: a simulator scenario file (jaxcal/sim/config.py) plus a `[sweep]` table.

    [sweep]
    trials = 4                       # Monte Carlo trials per cell (trial k: noise seed [seed, k])
    batch = 2                        # trials per task (default: all of a cell's trials)
    [sweep.axes]                     # dotted scenario keys -> value lists
    "block.height_m" = [60, 100]
    "noise.sigma_px" = [0.3, 0.6]

Every combination of the axes (a "cell") is applied to every [[scenario]], on top of
[defaults] and the scenario's own table. Valid keys: the Scenario fields (`calibration`,
`seed`, ...), `block.<BlockDesign field>`, `block.terrain.<Terrain field>`,
`block.camera.<CameraSpec field>`, `noise.<NoiseSpec field>` (`sweep_keys()` lists them).
[[dome_law]] tables are not swept (write a [[scenario]] with calibration = "dk1_fixed").

Errors (ValueError, one line, naming the file and the key): an unknown key (with the valid
keys), an empty sweep (no axes, an empty value list, no [[scenario]]), a value the scenario
rejects.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
import tomllib
from pathlib import Path

from ..sim.block import BlockDesign, CameraSpec, NoiseSpec
from ..sim.dome import Scenario
from ..sim.precal import CheckerboardSession
from ..sim.terrain import Terrain

_TOP = ("title", "description", "defaults", "session", "scenario", "dome_law", "sweep")
_SWEEP_KEYS = ("trials", "batch", "axes")
_NOT_SWEPT = ("name", "description", "design", "noise", "trials")


def _names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def sweep_keys() -> list[str]:
    """Every dotted key a `[sweep.axes]` entry may name."""
    keys = [n for n in _names(Scenario) if n not in _NOT_SWEPT]
    keys += [f"block.{n}" for n in _names(BlockDesign) if n not in ("terrain", "camera")]
    keys += [f"block.terrain.{n}" for n in _names(Terrain)]
    keys += [f"block.camera.{n}" for n in _names(CameraSpec)]
    keys += [f"noise.{n}" for n in _names(NoiseSpec)]
    return keys


@dataclasses.dataclass(frozen=True)
class Cell:
    """One combination of axis values: `index` in the grid, `values` {dotted key: value}."""

    index: int
    values: tuple[tuple[str, object], ...]

    def as_dict(self) -> dict:
        return dict(self.values)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A parsed sweep file: scenarios per cell, trials, batch size and the config hash."""

    path: str
    title: str
    axes: tuple[tuple[str, tuple], ...]  # (dotted key, values) in file order
    trials: int
    batch: int
    cells: tuple[Cell, ...]
    scenarios: tuple[tuple[Scenario, ...], ...]  # [cell][scenario]
    scenario_names: tuple[str, ...]
    session: CheckerboardSession
    config_hash: str

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.axes)

    @property
    def batches_per_cell(self) -> int:
        return math.ceil(self.trials / self.batch)


def _merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _set_dotted(table: dict, key: str, value) -> dict:
    out = copy.deepcopy(table)
    node = out
    *parents, last = key.split(".")
    for p in parents:
        node = node.setdefault(p, {})
    node[last] = value
    return out


def _positive_int(v, where: str) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        raise ValueError(f"{where} = {v!r}: must be an integer >= 1.")
    return v


def _preflight(sc: Scenario, where: str) -> None:
    """What the workers would only find out later (cheap): the true camera fits its model,
    the refined names exist, the flight plan can be laid out."""
    from ..camera import get_model
    from ..sim.block import flight_plan

    try:
        sc.design.camera.params()
        model = get_model(sc.model)
        bad = [n for n in sc.free_names() if n not in model.param_names]
        if bad:
            raise ValueError(f"refine names {bad} are not parameters of {sc.model} {list(model.param_names)}")
        flight_plan(sc.design)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def config_hash(data: dict) -> str:
    """sha256 of the parsed file (comments and layout do not count)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def load_sweep(path: str | os.PathLike) -> SweepConfig:
    """Parse and check a sweep file (see the module docstring); ValueError on bad input."""
    from ..sim.config import scenario_from_table

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"sweep file {path} does not exist.") from None
    except IsADirectoryError:
        raise ValueError(f"sweep file {path} is a folder; give the TOML file.") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    bad = sorted(set(data) - set(_TOP))
    if bad:
        raise ValueError(f"{path}: unknown top-level key(s) {bad}; valid are {list(_TOP)}.")
    if data.get("dome_law"):
        raise ValueError(f"{path}: [[dome_law]] tables are not swept; write them as [[scenario]] "
                         "tables with calibration = \"dk1_fixed\" and dk1 = ....")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise ValueError(f"{path}: no [sweep] table; add [sweep] with trials = N and [sweep.axes].")
    bad = sorted(set(sw) - set(_SWEEP_KEYS))
    if bad:
        raise ValueError(f"{path}: [sweep]: unknown key(s) {bad}; valid keys are {list(_SWEEP_KEYS)}.")
    trials = _positive_int(sw.get("trials", 1), f"{path}: [sweep] trials")
    batch = _positive_int(sw.get("batch", trials), f"{path}: [sweep] batch")
    batch = min(batch, trials)
    axes_t = sw.get("axes", {})
    if not isinstance(axes_t, dict) or not axes_t:
        raise ValueError(f"{path}: [sweep.axes] is empty: nothing to sweep; add e.g. "
                         "\"noise.sigma_px\" = [0.3, 0.6].")
    valid = sweep_keys()
    axes = []
    for key, values in axes_t.items():
        if isinstance(values, dict):  # a bare dotted key: TOML made it a nested table
            raise ValueError(f"{path}: [sweep.axes] {key}: quote dotted keys (\"{key}.…\" = [...]), "
                             f"valid keys are {valid}.")
        if key not in valid:
            raise ValueError(f"{path}: [sweep.axes] unknown key {key!r}; valid keys are {valid}.")
        if not isinstance(values, list):
            raise ValueError(f"{path}: [sweep.axes] \"{key}\" = {values!r}: must be a list of values.")
        if not values:
            raise ValueError(f"{path}: [sweep.axes] \"{key}\" = []: an empty list sweeps nothing.")
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise ValueError(f"{path}: [sweep.axes] \"{key}\" = {values!r}: values repeat.")
        axes.append((key, tuple(values)))
    scen = data.get("scenario", [])
    if not scen:
        raise ValueError(f"{path}: no [[scenario]] tables; every sweep cell is applied to each one.")
    defaults = {k: v for k, v in data.get("defaults", {}).items()}
    names = []
    for i, s in enumerate(scen):
        if "name" not in s:
            raise ValueError(f"{path}: scenario[{i}]: every scenario needs a name = \"...\".")
        names.append(s["name"])
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{path}: scenario names must be unique; repeated: {dup}.")
    cells, per_cell = [], []
    for ci, combo in enumerate(itertools.product(*[v for _, v in axes])):
        cell = Cell(ci, tuple((k, v) for (k, _), v in zip(axes, combo)))
        row = []
        for i, s in enumerate(scen):
            t = _merge(defaults, s)
            for key, v in cell.values:
                t = _set_dotted(t, key, list(v) if isinstance(v, list) else v)
            try:
                sc = scenario_from_table(t, f"{path}: scenario[{i}] {s['name']!r}")
                _preflight(sc, f"{path}: scenario[{i}] {s['name']!r}")
                row.append(sc)
            except (ValueError, TypeError) as e:
                where = ", ".join(f"\"{k}\" = {v!r}" for k, v in cell.values)
                raise ValueError(f"{e} (in the [sweep.axes] cell {where})") from None
        cells.append(cell)
        per_cell.append(tuple(row))
    try:
        session = CheckerboardSession(**data.get("session", {}))
    except TypeError as e:
        raise ValueError(f"{path}: [session]: {e}; valid keys are {_names(CheckerboardSession)}.") from None
    return SweepConfig(path=str(path), title=data.get("title", path.stem), axes=tuple(axes),
                       trials=trials, batch=batch, cells=tuple(cells), scenarios=tuple(per_cell),
                       scenario_names=tuple(names), session=session, config_hash=config_hash(data))
