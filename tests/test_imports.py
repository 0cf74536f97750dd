"""Import structure: every jaxcal module imports; the graph of imports between jaxcal modules
(read statically with `ast`) has no cycle; only the CLI imports jaxcal.commands.

Edges: `import jaxcal.x.y` and `from jaxcal.x import y` (relative or absolute) point at the
module named, `jaxcal.x.y` when it is a module, else the package `jaxcal.x` whose __init__
provides the name. Importing a submodule also runs its parent packages' __init__ files; that
is not counted as an edge, so a package re-exporting its own modules is no cycle.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import jaxcal

PACKAGE = Path(jaxcal.__file__).resolve().parent
REPO = PACKAGE.parent
NOT_IMPORTED = {"jaxcal.__main__"}  # `python -m jaxcal`: runs the CLI and exits on import
CLI = ("jaxcal.commands", "jaxcal.cli")


def _modules() -> dict[str, tuple[Path, bool]]:
    """{dotted name: (file, is_package)} of every module in jaxcal/."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(REPO).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


MODULES = _modules()


def _is_type_checking(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _import_nodes(tree: ast.AST, *, in_functions: bool):
    """Import statements of a module: those run on import (module and class level, inside
    if/try/with), plus those inside functions when `in_functions`; never TYPE_CHECKING blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif _is_type_checking(node):
            stack.extend(node.orelse)
        elif in_functions or not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            stack.extend(ast.iter_child_nodes(node))


def _targets(module: str, is_pkg: bool, node) -> set[str]:
    """The jaxcal modules an import statement of `module` points at."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".") if is_pkg else module.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            prefix = ".".join(base + ([node.module] if node.module else []))
        else:
            prefix = node.module or ""
        names = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix for a in node.names]
    out = set()
    for name in names:
        while name and name not in MODULES:  # `import jaxcal.x.y as z` of a non-module name
            name = name.rpartition(".")[0]
        if name.startswith("jaxcal") and name != module:
            out.add(name)
    return out


def import_graph(*, in_functions: bool) -> dict[str, set[str]]:
    graph = {}
    for name, (path, is_pkg) in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        graph[name] = set().union(*(_targets(name, is_pkg, n)
                                    for n in _import_nodes(tree, in_functions=in_functions)))
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def subpackage(module: str) -> str:
    """jaxcal.ba.solve -> jaxcal.ba; jaxcal.adjust -> jaxcal.adjust; jaxcal -> jaxcal."""
    return ".".join(module.split(".")[:2])


@pytest.mark.parametrize("name", sorted(set(MODULES) - NOT_IMPORTED))
def test_every_jaxcal_module_imports(name):
    importlib.import_module(name)


def test_module_imports_have_no_cycle():
    assert cycles(import_graph(in_functions=False)) == []


# The bundle-adjustment core is being rewritten (issue 10); its one known cycle, reported to the
# engineer doing it: ba.linear imports ba.sparse inside a function, ba.sparse imports ba.linear
# (ReducedCameraSystem, _SymmetricSolver). Delete the entry once it is gone.
def test_module_imports_have_no_cycle_counting_imports_inside_functions():
    # a function-level import is for import speed (cv2, pycolmap, the solver), not a way
    # round a cycle
    assert cycles(import_graph(in_functions=True)) == []


def test_subpackages_import_each_other_in_one_direction():
    graph = {}
    for a, deps in import_graph(in_functions=True).items():
        graph.setdefault(subpackage(a), set()).update(subpackage(b) for b in deps if subpackage(b) != subpackage(a))
    assert cycles(graph) == []


def _script_imports(path: Path) -> set[str]:
    """Absolute module names a file outside jaxcal/ imports (anywhere in it)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def test_only_the_cli_imports_jaxcal_commands():
    def is_commands(name):
        return name == "jaxcal.commands" or name.startswith("jaxcal.commands.")

    offenders = sorted(f"{a} -> {b}" for a, deps in import_graph(in_functions=True).items()
                       for b in deps if is_commands(b) and not a.startswith(CLI))
    for folder in ("tests", "benchmarks", "examples"):
        for path in sorted((REPO / folder).rglob("*.py")):
            offenders += [f"{path.relative_to(REPO)} -> {b}" for b in sorted(_script_imports(path))
                          if is_commands(b)]
    assert offenders == []


def test_the_import_graph_sees_known_edges():
    # guards the static analysis itself: relative, absolute, package and function-level imports
    top, full = import_graph(in_functions=False), import_graph(in_functions=True)
    assert "jaxcal.camera._registry" in top["jaxcal.camera._project"]  # from ._registry import
    assert "jaxcal.camera" in top["jaxcal.geometry.triangulate"]  # from ..camera import get_model
    assert "jaxcal.commands" in top["jaxcal.cli"] or "jaxcal.commands" in full["jaxcal.cli"]
    assert "jaxcal.validate.colmap" in full["jaxcal.commands.colmap_check"]  # inside run()
    assert "jaxcal.validate.colmap" not in top["jaxcal.commands.colmap_check"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
