"""The layers the package is built in: the data model below io and ba, the workflows above
every library package and below the CLI, and the old import paths kept as aliases.

Imports are read statically with `ast`, function-level ones included (a lazy import is still
a dependency); `tests/test_imports.py` checks the whole graph for cycles.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import jaxcal

PACKAGE = Path(jaxcal.__file__).resolve().parent


def _imports(path: Path) -> set[str]:
    """Absolute dotted names of the jaxcal modules or packages a file imports (any level)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    base = parts[:-1]  # the package a relative import is resolved against
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("jaxcal"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = base[: len(base) - (node.level - 1)]
                name = ".".join(pkg + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("jaxcal"):
                out.update(f"{name}.{a.name}" for a in node.names)
    return out


def _package_imports(package: str) -> dict[str, set[str]]:
    """{file: imported names} for every file of jaxcal.<package>."""
    root = PACKAGE / package
    files = [root.with_suffix(".py")] if root.with_suffix(".py").is_file() else sorted(root.rglob("*.py"))
    return {str(f.relative_to(PACKAGE.parent)): _imports(f) for f in files}


def _offenders(package: str, forbidden: tuple[str, ...]) -> list[str]:
    return sorted(f"{f}: {n}" for f, names in _package_imports(package).items() for n in names
                  if any(n == p or n.startswith(p + ".") for p in forbidden))


# The layers of jaxcal/__init__.py's docstring: a package imports from its own layer or those
# before it (runtime and the private top-level modules, _fileio and the like, are plumbing for
# every layer).
LAYERS = (("runtime", "camera", "geometry"), ("model",), ("io",), ("ba",),
          ("block", "calib", "rig", "sim", "report", "design", "handeye", "turntable", "validate",
           "sweep"),
          ("workflows",), ("commands", "cli", "adjust", "sfm"))


def test_packages_import_only_their_own_layer_or_the_ones_below():
    rank = {p: i for i, layer in enumerate(LAYERS) for p in layer}
    packages = sorted(p.stem if p.suffix == ".py" else p.name for p in PACKAGE.iterdir()
                      if not p.name.startswith("_") and (p.suffix == ".py" or (p / "__init__.py").is_file()))
    assert sorted(rank) == packages, "a new package: place it in LAYERS"
    bad = []
    for p in packages:
        for f, names in _package_imports(p).items():
            for n in names:
                q = n.split(".")[1] if n.count(".") else None
                if q in rank and rank[q] > rank[p]:
                    bad.append(f"{f}: {n}")
    assert bad == []


def test_model_depends_only_on_camera_and_geometry():
    allowed = ("jaxcal.model", "jaxcal.camera", "jaxcal.geometry")
    bad = sorted(f"{f}: {n}" for f, names in _package_imports("model").items() for n in names
                 if not any(n == p or n.startswith(p + ".") for p in allowed))
    assert bad == []


def test_io_reads_and_writes_the_model_without_the_solver():
    assert _offenders("io", ("jaxcal.ba", "jaxcal.block", "jaxcal.workflows")) == []


def test_ba_does_not_import_io_or_the_layers_above():
    assert _offenders("ba", ("jaxcal.io", "jaxcal.block", "jaxcal.workflows", "jaxcal.commands")) == []


@pytest.mark.parametrize("package", ["camera", "geometry", "model", "io", "ba", "block", "sim",
                                     "calib", "report", "rig", "handeye", "turntable", "design",
                                     "validate", "sweep"])
def test_library_packages_do_not_import_the_workflows_or_the_cli(package):
    assert _offenders(package, ("jaxcal.workflows", "jaxcal.commands", "jaxcal.cli")) == []


def test_the_cli_calls_the_workflows_not_their_old_paths():
    old = ("jaxcal.adjust", "jaxcal.sfm", "jaxcal.block.workflow", "jaxcal.block.compare")
    assert _offenders("commands", old) == []


@pytest.mark.parametrize("old, new, names", [
    ("jaxcal.ba.problem", "jaxcal.model.problem", ["BundleProblem", "Cameras", "Images",
                                                   "Observations", "Control", "CheckPoints"]),
    ("jaxcal.ba.rig_layout", "jaxcal.model.rig_layout", ["RigLayout"]),
    ("jaxcal.ba", "jaxcal.model", ["BundleProblem", "RigLayout"]),
    ("jaxcal.adjust", "jaxcal.workflows.adjust", ["adjust_file", "weak_points", "input_kind"]),
    ("jaxcal.sfm", "jaxcal.workflows.sfm", ["sfm"]),
    ("jaxcal.block.workflow", "jaxcal.workflows.block", ["load_block", "adjust_block",
                                                         "write_block_outputs", "adjust_with_control"]),
    ("jaxcal.block.compare", "jaxcal.workflows.compare", ["compare_block", "recommendation"]),
])
def test_old_import_paths_name_the_same_objects(old, new, names):
    a, b = importlib.import_module(old), importlib.import_module(new)
    for n in names:
        assert getattr(a, n) is getattr(b, n), n


def test_io_control_points_are_the_model_ones_with_their_crs_read():
    from jaxcal.io.gcp import ControlPoints
    from jaxcal.model import ControlPoints as Data

    assert issubclass(ControlPoints, Data)
    assert not hasattr(Data, "crs_obj") and hasattr(ControlPoints, "local_frame")


def _long_functions(root: Path, limit: int = 120) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name} ({n} lines)")
    return out


@pytest.mark.parametrize("package", ["model", "workflows", "commands"])
def test_layer_functions_fit_on_a_screen(package):
    assert _long_functions(PACKAGE / package) == []


def test_no_module_over_600_lines_and_no_function_over_120():
    long_files = [f"{p.relative_to(PACKAGE)} ({p.read_text().count(chr(10))} lines)"
                  for p in sorted(PACKAGE.rglob("*.py")) if p.read_text().count("\n") > 600]
    assert long_files == [] and _long_functions(PACKAGE) == []
